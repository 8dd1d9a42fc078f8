"""3RScan metadata fields: scan ids, JSON files, column-major transforms, change lists.

Shared by the reader (``cgb.scenes.rscan.reader``) and the writer; every problem is a
``DatasetError`` naming the file and the field.
"""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cgb.scenes.errors import DatasetError
from cgb.scenes.model import STRUCTURE_LABELS, ChangeStatus, ObjectInstance, Scan

MILLIMETRE_TRANSLATION = 100.0
"""A transform translating farther than this (metres) is taken to be in millimetres."""
STATIC_TRANSLATION = 0.01
"""A rigid entry moving less than this (metres) and ..."""
STATIC_ROTATION = math.radians(1.0)
"""... rotating less than this (radians) counts as static."""
RIGID_TOLERANCE = 1e-4
"""Largest |R^T R - I| entry of a transform's rotation part that still counts as a rotation."""


def validate_scan_id(scan_id: object, where: str | Path, field: str) -> str:
    """Return ``scan_id`` if it is safe as a folder name, else raise ``DatasetError``."""
    if not isinstance(scan_id, str) or not scan_id.strip():
        raise DatasetError(where, field, f"scan id must be a non-empty string, got {scan_id!r}")
    if "/" in scan_id or "\\" in scan_id or "\0" in scan_id or ".." in scan_id or scan_id in (".",):
        raise DatasetError(where, field, f"unsafe scan id {scan_id!r} (path separators or '..')")
    return scan_id


@dataclass
class SceneEntry:
    """One scene of ``3RScan.json`` with its scan ids checked."""

    position: int
    """Index of the entry in ``3RScan.json``."""
    reference: str
    """Reference scan id."""
    split: str
    """``type`` field (train / validation / test), may be empty."""
    rescans: list[dict | DatasetError]
    """Per rescan (in file order): its entry, or why it cannot be used."""

    def field(self, j: int | None = None) -> str:
        return f"[{self.position}]" if j is None else f"[{self.position}].scans[{j}]"


def parse_index(data: object, path: Path) -> list[SceneEntry | DatasetError]:
    """Check the structure and scan ids of ``3RScan.json`` content (a list of scenes).

    A scene entry that is not usable (not an object, bad reference id, a
    reference already listed, ``scans`` not a list) becomes its
    ``DatasetError``; so does a rescan with a bad id, the id of its own
    reference, or an id listed earlier in the file. Every scan id is used once.
    """
    if not isinstance(data, list):
        raise DatasetError(path, "", "expected a list of scenes")
    seen: dict[str, str] = {}

    def claim(scan_id: object, field: str) -> str:
        sid = validate_scan_id(scan_id, path, field)
        if sid in seen:
            raise DatasetError(path, field, f"scan {sid!r} is already listed at {seen[sid]}")
        seen[sid] = field
        return sid

    out: list[SceneEntry | DatasetError] = []
    for i, e in enumerate(data):
        try:
            if not isinstance(e, dict):
                raise DatasetError(path, f"[{i}]", "scene entry must be an object")
            scans = e.get("scans")
            if scans is not None and not isinstance(scans, list):
                raise DatasetError(path, f"[{i}].scans", f"expected a list of rescans, got {scans!r:.40}")
            entry = SceneEntry(i, claim(e.get("reference"), f"[{i}].reference"), str(e.get("type") or ""), [])
        except DatasetError as err:
            out.append(err)
            continue
        for j, r in enumerate(scans or []):
            field = entry.field(j)
            try:
                if not isinstance(r, dict):
                    raise DatasetError(path, field, "rescan entry must be an object")
                if r.get("reference") == entry.reference:
                    raise DatasetError(path, f"{field}.reference",
                                       f"rescan id {entry.reference!r} is the scene's own reference scan")
                claim(r.get("reference"), f"{field}.reference")
                entry.rescans.append(r)
            except DatasetError as err:
                entry.rescans.append(err)
        out.append(entry)
    return out


def load_json(path: Path) -> object:
    """Parse a JSON file; missing or truncated files raise ``DatasetError``."""
    if not path.is_file():
        raise DatasetError(path, "", "missing file")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise DatasetError(path, f"line {e.lineno} column {e.colno}", f"invalid or truncated JSON ({e.msg})") from e
    except (OSError, UnicodeDecodeError) as e:
        raise DatasetError(path, "", f"cannot read file ({e})") from e


def parse_transform(values: object, path: str | Path, field: str) -> np.ndarray:
    """(4, 4) float64 from 3RScan's 16 column-major numbers (``reshape(4, 4).T``).

    The matrix must be rigid: finite, last row 0 0 0 1, rotation part
    orthonormal within ``RIGID_TOLERANCE`` with determinant +1.
    """
    try:
        a = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise DatasetError(path, field, f"transform must be 16 numbers ({e})") from e
    if a.shape != (16,) or not np.all(np.isfinite(a)):
        raise DatasetError(path, field, f"transform must be 16 finite numbers, got {np.shape(values)} {values!r:.80}")
    m = a.reshape(4, 4).T
    if not np.allclose(m[3], [0, 0, 0, 1], atol=1e-6):
        raise DatasetError(path, field, f"transform's last row must be 0 0 0 1 (column-major), got {m[3].tolist()}")
    r = m[:3, :3]
    err, det = float(np.abs(r.T @ r - np.eye(3)).max()), float(np.linalg.det(r))
    if err > RIGID_TOLERANCE or det < 0:
        # A scale, shear or mirror: the scan would come out wrongly sized (a scale of 1000 makes
        # every later stage grow without bound) or flattened (a singular matrix).
        kind = "a mirror (det -1)" if err <= RIGID_TOLERANCE else f"|R^T R - I| up to {err:.3g}, det {det:.3g}"
        raise DatasetError(path, field, f"not a rigid transform: {kind}")
    if np.linalg.norm(m[:3, 3]) > MILLIMETRE_TRANSLATION:
        # 3RScan's FAQ says some translations are in millimetres; no room is this large in metres.
        warnings.warn(f"{path}: {field}: translation {m[:3, 3].tolist()} read as millimetres", stacklevel=2)
        m[:3, 3] *= 1e-3
    return m


def is_identity(m: np.ndarray) -> bool:
    """True when a rigid 4x4 transform moves by < 1 cm and turns by < 1 degree."""
    c = (np.trace(m[:3, :3]) - 1.0) / 2.0
    return bool(np.linalg.norm(m[:3, 3]) < STATIC_TRANSLATION and math.acos(np.clip(c, -1, 1)) < STATIC_ROTATION)


def annotated_changes(entry: dict, reference: Scan, rescan: Scan, path: Path, field: str) -> dict[int, ChangeStatus]:
    """Change status per non-structure object from a 3RScan rescan entry and object presence.

    Not in the rescan: removed; only in the rescan: added; a rigid entry with a
    non-identity transform, or a nonrigid entry: moved; otherwise static.
    3RScan's rigid transforms map the instance from the reference to the
    rescan; whether they include the scan alignment is not documented, so an
    entry is static if either ``T`` or ``T_rescan2ref @ T`` is the identity.
    """
    align = parse_transform(entry.get("transform"), path, f"{field}.transform")
    moved: set[int] = set()
    for j, r in enumerate(entry.get("rigid") or []):
        try:
            oid = int(r["instance_reference"])
        except (KeyError, TypeError, ValueError) as e:
            raise DatasetError(path, f"{field}.rigid[{j}].instance_reference", f"missing or not an integer ({e!r})") from e
        if "transform" in r:
            t = parse_transform(r["transform"], path, f"{field}.rigid[{j}].transform")
            if not (is_identity(t) or is_identity(align @ t)):
                moved.add(oid)
    try:
        moved |= {int(i) for i in entry.get("nonrigid") or []}
    except (TypeError, ValueError) as e:
        raise DatasetError(path, f"{field}.nonrigid", f"expected object ids ({e!r})") from e

    def keep(o: ObjectInstance) -> bool:
        return not (o.is_structure or o.label in STRUCTURE_LABELS)

    a = {i for i, o in reference.objects.items() if keep(o)}
    b = {i for i, o in rescan.objects.items() if keep(o)}
    out: dict[int, ChangeStatus] = {}
    for oid in sorted(a | b):
        if oid not in b:
            out[oid] = ChangeStatus.REMOVED
        elif oid not in a:
            out[oid] = ChangeStatus.ADDED
        else:
            out[oid] = ChangeStatus.MOVED if oid in moved else ChangeStatus.STATIC
    return out


def annotated_motions(entry: dict, reference_to_standard: np.ndarray, path: Path, field: str) -> dict[int, np.ndarray]:
    """objectId -> (4, 4) T_s motion of every ``rigid`` entry with a transform that is not the identity.

    3RScan's transforms are in the reference's native frame; ``reference_to_standard``
    brings them into T_s (``S T S^-1``).
    """
    s = np.asarray(reference_to_standard, np.float64)
    s_inv = np.linalg.inv(s)
    out: dict[int, np.ndarray] = {}
    for j, r in enumerate(entry.get("rigid") or []):
        if not isinstance(r, dict) or "transform" not in r:
            continue
        t = parse_transform(r["transform"], path, f"{field}.rigid[{j}].transform")
        if not is_identity(t):
            out[int(r["instance_reference"])] = s @ t @ s_inv
    return out
