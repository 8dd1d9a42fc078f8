"""Reader for roots in the 3RScan layout (real 3RScan or our synthetic rooms).

Layout (see REFERENCE.md "3RScan format")::

    ROOT/3RScan.json      scenes: reference scan, rescans with rescan->reference
                          transforms (16 numbers, column-major) and the rigid /
                          removed / nonrigid instance lists
    ROOT/objects.json     per scan: objects (id, global_id, label, attributes;
                          ours add front_yaw, radians in the scan's native frame)
    ROOT/<scan>/semseg.v2.json                    segGroups: objectId, label, obb
    ROOT/<scan>/labels.instances.annotated.v2.ply per vertex objectId (+ rgb ...)
    ROOT/<scan>/mesh.refined.v2.obj               mesh; mesh.refined.mtl and
                                                  mesh.refined_0.png when textured
    ROOT/<scan>/sequence/                         RGB-D frames (``cgb.scenes.rscan.sequence``)

Everything is returned in the standardized frame T_s of each scene's
reference scan (``cgb.scenes.rscan.standardize``); ``Scan.to_standard`` maps a scan's
native file coordinates to T_s (rescan: ``T_ref_std @ T_rescan2ref``).

Bad input raises ``DatasetError`` naming the file and field: besides broken
files, a transform that is not rigid (``index.parse_transform``), a scan
with a vertex farther than ``MAX_SCENE_EXTENT`` from the scene origin (a
scale or unit error), and a ``3RScan.json`` that lists a scan id twice or a
reference as its own rescan (``index.parse_index``). With
``load_root(..., skip_bad=True)`` a scan that fails, for any reason, is left out (a bad
reference scan drops its whole scene), a ``warnings.warn`` is issued and the
error is appended to the optional ``report`` list. ``iter_scenes`` yields
scenes one at a time (the full 3RScan does not fit in memory at once),
``load_scene`` reads one scene, ``scene_index`` lists scenes without reading
scans, ``read_scan`` reads one scan given its ``to_standard``.
"""

from __future__ import annotations

import contextlib
import copy
import math
import os
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from cgb.geometry.boxes import OrientedBox
from cgb.scenes.categories import category_of
from cgb.scenes.errors import DatasetError
from cgb.scenes.model import (
    Mesh,
    ObjectInstance,
    Scan,
    SceneHistory,
)
from cgb.scenes.rscan.index import (
    MILLIMETRE_TRANSLATION,
    STATIC_ROTATION,
    STATIC_TRANSLATION,
    SceneEntry,
    annotated_changes,
    annotated_motions,
    is_identity,
    load_json,
    parse_index,
    parse_transform,
    validate_scan_id,
)
from cgb.scenes.rscan.objio import read_mtl_texture, read_obj
from cgb.scenes.rscan.plyio import read_ply
from cgb.scenes.rscan.sequence import (
    load_sequence_frame,
    read_image,
    read_sequence,
    read_sequence_info,
)
from cgb.scenes.rscan.standardize import standardizing_transform, z_yaw

INDEX_FILE = "3RScan.json"
SYNTHETIC_FILE = "synthetic.json"
"""Written beside ``3RScan.json`` by the synthetic generator: its scan model and, per rescan, the
true registration error and the unannotated nudges. Not part of 3RScan; this reader and methods
never read it (``cgb inspect`` and provenance do, through ``cgb.scenes.synthetic.realism``)."""
OBJECTS_FILE = "objects.json"
MESH_FILE = "mesh.refined.v2.obj"
LABELS_FILE = "labels.instances.annotated.v2.ply"
SEMSEG_FILE = "semseg.v2.json"
MAX_SCENE_EXTENT = 100.0
"""Metres from the scene origin beyond which a vertex means a scale or unit error (no room is this big)."""

__all__ = [
    "DatasetError", "load_root", "iter_scenes", "load_scene", "scene_index", "read_scan", "parse_transform", "validate_scan_id",
    "read_sequence", "read_sequence_info", "load_sequence_frame", "is_identity", "annotated_changes",
    "MILLIMETRE_TRANSLATION", "STATIC_ROTATION", "STATIC_TRANSLATION", "load_json",
]


def _category(label: str) -> str:
    return category_of(label)


@dataclass
class _ObjectMeta:
    label: str | None
    global_id: int | None
    attributes: dict
    front_yaw: float | None


def _read_objects_index(root: Path) -> dict[str, dict[int, _ObjectMeta]]:
    """objects.json parsed (cached per file version: it is large for the real 3RScan)."""
    path = root / OBJECTS_FILE
    try:
        st = os.stat(path)
    except OSError:
        raise DatasetError(path, "", "missing file") from None
    return _read_objects_cached(str(path), st.st_mtime_ns, st.st_size)


@lru_cache(maxsize=4)
def _read_objects_cached(path_s: str, _mtime: int, _size: int) -> dict[str, dict[int, _ObjectMeta]]:
    path = Path(path_s)
    data = load_json(path)
    scans = data.get("scans") if isinstance(data, dict) else None
    if not isinstance(scans, list):
        raise DatasetError(path, "scans", "expected a list")
    out: dict[str, dict[int, _ObjectMeta]] = {}
    for i, s in enumerate(scans):
        try:
            meta = {}
            for o in s.get("objects", []):
                gid = o.get("global_id")
                yaw = o.get("front_yaw")
                meta[int(o["id"])] = _ObjectMeta(
                    o.get("label"), int(gid) if gid not in (None, "") else None,
                    dict(o.get("attributes") or {}), float(yaw) if yaw is not None else None,
                )
            out[str(s["scan"])] = meta
        except (KeyError, TypeError, ValueError, AttributeError) as e:
            raise DatasetError(path, f"scans[{i}]", f"bad object entry ({e!r})") from e
    return out


def _obb(group: dict, to_std: np.ndarray, path: Path, field: str) -> OrientedBox | None:
    """3RScan obb (centroid, axesLengths, normalizedAxes rows) -> OrientedBox about z in T_s."""
    obb = group.get("obb")
    if obb is None:
        return None
    try:
        c = np.asarray(obb["centroid"], float).reshape(3)
        lengths = np.asarray(obb["axesLengths"], float).reshape(3)
        axes = np.asarray(obb["normalizedAxes"], float).reshape(3, 3)  # row i = axis i
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(lengths)) and np.all(np.isfinite(axes))):
            raise ValueError("non-finite number")
    except (KeyError, TypeError, ValueError) as e:
        raise DatasetError(path, f"{field}.obb", f"needs centroid (3), axesLengths (3), normalizedAxes (9): {e!r}") from e
    axes_s = axes @ to_std[:3, :3].T
    up = int(np.argmax(np.abs(axes_s[:, 2])))
    horiz = [i for i in range(3) if i != up]
    a = axes_s[horiz[0]]
    yaw = math.atan2(a[1], a[0])
    center = to_std[:3, :3] @ c + to_std[:3, 3]
    return OrientedBox(center, [lengths[horiz[0]], lengths[horiz[1]], lengths[up]], yaw)


@dataclass
class _Native:
    """A scan's files parsed, still in native coordinates."""

    obj_vertices: np.ndarray
    faces: np.ndarray
    colors: np.ndarray | None
    face_uv: np.ndarray | None
    texture: np.ndarray | None
    vertex_ids: np.ndarray
    groups: dict[int, dict]


def _read_native(folder: Path) -> _Native:
    semseg_path = folder / SEMSEG_FILE
    semseg = load_json(semseg_path)
    raw_groups = semseg.get("segGroups") if isinstance(semseg, dict) else None
    if not isinstance(raw_groups, list):
        raise DatasetError(semseg_path, "segGroups", "expected a list")
    groups: dict[int, dict] = {}
    for i, g in enumerate(raw_groups):
        try:
            groups[int(g["objectId"] if "objectId" in g else g["id"])] = g
        except (KeyError, TypeError, ValueError) as e:
            raise DatasetError(semseg_path, f"segGroups[{i}].objectId", f"missing or not an integer ({e!r})") from e

    mesh_path, ply_path = folder / MESH_FILE, folder / LABELS_FILE
    for p in (mesh_path, ply_path):
        if not p.is_file():
            raise DatasetError(p, "", "missing file")
    obj = read_obj(mesh_path)
    ply = read_ply(ply_path)
    if "objectId" not in ply.vertex:
        raise DatasetError(ply_path, "objectId", "vertex property missing")
    ids = ply.vertex["objectId"].astype(np.int32)
    unknown = sorted(set(np.unique(ids).tolist()) - set(groups) - {0})
    if unknown:
        raise DatasetError(ply_path, "objectId", f"ids {unknown[:10]} are not in {SEMSEG_FILE} segGroups")
    if len(ids) != len(obj.vertices):
        # Different vertex sets: carry each OBJ vertex the id of the nearest PLY vertex.
        from scipy.spatial import cKDTree

        pts = np.stack([ply.vertex[k] for k in ("x", "y", "z")], axis=1)
        warnings.warn(f"{ply_path}: {len(ids)} vertices vs {len(obj.vertices)} in {MESH_FILE}; "
                      "mapping objectIds by nearest vertex", stacklevel=3)
        ids = ids[cKDTree(pts).query(obj.vertices)[1]]

    colors, texture, face_uv = obj.colors, None, None
    if obj.face_uv is not None and obj.mtllib:
        mtl = folder / obj.mtllib
        tex_name = read_mtl_texture(mtl) if mtl.is_file() else None
        if tex_name and (folder / tex_name).is_file():
            texture = read_image(folder / tex_name, "RGB", "texture").astype(np.uint8)
            face_uv = obj.face_uv
        else:
            warnings.warn(f"{mesh_path}: has texture coordinates but {obj.mtllib} names no readable "
                          "texture; using vertex colours", stacklevel=3)
    if texture is None and colors is None:
        if all(k in ply.vertex for k in ("red", "green", "blue")) and len(ply.vertex["red"]) == len(obj.vertices):
            colors = np.stack([ply.vertex[k] for k in ("red", "green", "blue")], axis=1).astype(np.uint8)
        else:
            colors = np.full((len(obj.vertices), 3), 200, dtype=np.uint8)  # no colour anywhere: plain grey
    return _Native(obj.vertices, obj.faces, colors, face_uv, texture, ids, groups)


def _build_scan(scan_id: str, scene_id: str, folder: Path, native: _Native, to_std: np.ndarray,
                meta: dict[int, _ObjectMeta], transform_field: str = "") -> Scan:
    v = native.obj_vertices @ to_std[:3, :3].T + to_std[:3, 3]
    far = np.abs(v).max(axis=1)
    if far.size and far.max() > MAX_SCENE_EXTENT:
        k = int(np.argmax(far))
        hint = f" or in {INDEX_FILE} {transform_field}" if transform_field else ""
        raise DatasetError(folder / MESH_FILE, "v", f"vertex {k + 1} lies at {np.round(v[k], 1).tolist()} m in the "
                           f"scene frame, beyond {MAX_SCENE_EXTENT:.0f} m: a scale or unit error in the mesh{hint}")
    mesh = Mesh(v.astype(np.float32), native.faces, native.colors, native.vertex_ids,
                native.face_uv, native.texture, source=str(folder / MESH_FILE))
    yaw0 = z_yaw(to_std)
    semseg_path = folder / SEMSEG_FILE
    order = np.argsort(native.vertex_ids, kind="stable")
    sorted_ids = native.vertex_ids[order]
    objects: dict[int, ObjectInstance] = {}
    for oid, g in sorted(native.groups.items()):
        lo, hi = np.searchsorted(sorted_ids, [oid, oid + 1])
        if oid <= 0 or hi == lo:
            continue  # annotated but no geometry: nothing to ground
        m = meta.get(oid)
        label = str(g.get("label") or (m.label if m else "") or "unknown")
        objects[oid] = ObjectInstance(
            id=oid, label=label, category=_category(label), vertices=mesh.vertices[order[lo:hi]],
            obb=_obb(g, to_std, semseg_path, f"segGroups[objectId={oid}]"),
            front_yaw=(m.front_yaw + yaw0) if m and m.front_yaw is not None else None,
            global_id=m.global_id if m else None, attributes=copy.deepcopy(m.attributes) if m else {},
        )
    return Scan(scan_id, scene_id, mesh, objects, to_std, folder)


def read_scan(root: str | Path, scan_id: str, to_standard: np.ndarray | None = None,
              *, scene_id: str | None = None) -> Scan:
    """Read one scan folder; ``to_standard`` defaults to its own standardizing transform."""
    root = Path(root)
    validate_scan_id(scan_id, root, "scan id")
    meta = _read_objects_index(root).get(scan_id, {}) if (root / OBJECTS_FILE).is_file() else {}
    with _scan_errors(root / scan_id):
        native = _read_native(root / scan_id)
        if to_standard is None:
            to_standard = standardizing_transform(native.obj_vertices, native.faces)
        return _build_scan(scan_id, scene_id or scan_id, root / scan_id, native, to_standard, meta)


@contextlib.contextmanager
def _scan_errors(folder: Path) -> Iterator[None]:
    """Any failure while reading the scan in ``folder`` becomes a ``DatasetError`` naming it."""
    try:
        yield
    except DatasetError:
        raise
    except Exception as e:  # noqa: BLE001 - a damaged scan must name itself, not end in a traceback
        raise DatasetError(folder, "", f"cannot read scan ({type(e).__name__}: {e})") from e


def _scene_entries(root: Path) -> list[SceneEntry | DatasetError]:
    path = root / INDEX_FILE
    return parse_index(load_json(path), path)


def _load_scene(root: Path, entry: SceneEntry, meta: dict, skip_bad: bool,
                report: list | None) -> SceneHistory:
    index = root / INDEX_FILE
    ref_id = entry.reference
    with _scan_errors(root / ref_id):
        native = _read_native(root / ref_id)
        t_std = standardizing_transform(native.obj_vertices, native.faces)
        reference = _build_scan(ref_id, ref_id, root / ref_id, native, t_std, meta.get(ref_id, {}))
    rescans, annotated, motions = [], {}, {}
    for j, s in enumerate(entry.rescans):
        field = entry.field(j)
        try:
            if isinstance(s, DatasetError):
                raise s
            sid = s["reference"]
            t = parse_transform(s.get("transform"), index, f"{field}.transform")
            with _scan_errors(root / sid):
                scan = _build_scan(sid, ref_id, root / sid, _read_native(root / sid), t_std @ t,
                                   meta.get(sid, {}), f"{field}.transform")
                annotated[sid] = annotated_changes(s, reference, scan, index, field)
                motions[sid] = annotated_motions(s, t_std, index, field)
        except DatasetError as e:
            if not skip_bad:
                raise
            _report(e, report)
            continue
        rescans.append(scan)
    return SceneHistory(reference, rescans, annotated, motions, split=entry.split)


def _report(e: DatasetError, report: list | None) -> None:
    warnings.warn(f"skipping bad scan: {e}", stacklevel=4)
    if report is not None:
        report.append(e)


def _open_root(path: str | Path) -> tuple[Path, list[SceneEntry | DatasetError]]:
    root = Path(path)
    if not root.is_dir():
        raise DatasetError(root, "", "root folder does not exist")
    return root, _scene_entries(root)


def iter_scenes(path: str | Path, *, skip_bad: bool = False, report: list | None = None,
                only: set[str] | None = None) -> Iterator[SceneHistory]:
    """Yield the scenes of a root one at a time (bounded memory for the full 3RScan).

    Same rules as ``load_root``; ``only`` restricts to these reference scan ids.
    """
    root, entries = _open_root(path)
    meta = _read_objects_index(root)
    for entry in entries:
        if only is not None and not (isinstance(entry, SceneEntry) and entry.reference in only):
            continue
        try:
            if isinstance(entry, DatasetError):
                raise entry
            scene = _load_scene(root, entry, meta, skip_bad, report)
        except DatasetError as e:
            if not skip_bad:
                raise
            _report(e, report)
            continue
        yield scene


def load_root(path: str | Path, *, skip_bad: bool = False, report: list | None = None) -> list[SceneHistory]:
    """Read every scene of a 3RScan-layout root, in ``3RScan.json`` order.

    ``skip_bad``: leave out scans (and scenes whose reference scan) fail to
    read, warn, and append each ``DatasetError`` to ``report`` if given.
    Root-level files (``3RScan.json``, ``objects.json``) must always be valid.
    """
    return list(iter_scenes(path, skip_bad=skip_bad, report=report))


def load_scene(path: str | Path, reference_id: str, *, skip_bad: bool = False,
               report: list | None = None) -> SceneHistory:
    """Read one scene by its reference scan id (``KeyError`` if the root has no such scene)."""
    for scene in iter_scenes(path, skip_bad=skip_bad, report=report, only={reference_id}):
        return scene
    raise KeyError(f"{Path(path) / INDEX_FILE}: no readable scene with reference {reference_id!r}")


def scene_index(path: str | Path, *, skip_bad: bool = False, report: list | None = None) -> list[dict]:
    """Validated ``3RScan.json`` summary without reading any scan: per scene
    ``{"reference": id, "type": split, "rescans": [ids]}``. With ``skip_bad``
    unusable entries are left out (and appended to ``report``)."""
    _, entries = _open_root(path)
    out = []
    for e in entries:
        bad = [e] if isinstance(e, DatasetError) else [r for r in e.rescans if isinstance(r, DatasetError)]
        if bad and not skip_bad:
            raise bad[0]
        if report is not None:
            report.extend(bad)
        if isinstance(e, SceneEntry):
            out.append({"reference": e.reference, "type": e.split,
                        "rescans": [r["reference"] for r in e.rescans if isinstance(r, dict)]})
    return out
