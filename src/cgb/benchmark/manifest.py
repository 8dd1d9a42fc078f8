"""Reading a benchmark's ``manifest.json``: every field a reader uses is checked for its type.

``read_manifest(bench)`` returns the manifest as a dict after checking the
fields that ``cgb run``, the API and the reports read (``root`` a string,
``memory`` / ``config`` / ``counts`` / ``problems`` / ``digests`` objects,
``memory.width`` / ``memory.height`` integers, ``memory.dir`` and
``memory.mode`` strings, ``memory.frames`` an object of integers); a manifest
that fails is a ``ManifestError`` naming the file and the field, never a
``TypeError`` further on. ``scene_root(bench, manifest)`` resolves ``root``
against the benchmark folder.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

MANIFEST = "manifest.json"

_OBJECTS = ("memory", "config", "counts", "problems", "digests", "diagnostics")
_MEMORY_TYPES: dict[str, tuple[type, ...]] = {"width": (int,), "height": (int,), "dir": (str,),
                                              "mode": (str,), "frames": (dict,), "roles": (dict,),
                                              "intrinsics": (dict,)}


class ManifestError(ValueError):
    """A ``manifest.json`` that cannot be read or has a field of the wrong type (one line, file and field)."""


def _kind(v: Any) -> str:
    return {dict: "an object", list: "a list", str: "a string", bool: "a boolean", type(None): "null",
            int: "a number", float: "a number"}.get(type(v), type(v).__name__)


def check_manifest(path: Path, m: Any) -> dict[str, Any]:
    """``m`` (the parsed ``path``) when its fields have the types readers expect; ``ManifestError`` else."""
    if not isinstance(m, dict):
        raise ManifestError(f"{path}: must be a JSON object, not {_kind(m)}")
    if "root" in m and not isinstance(m["root"], str):
        raise ManifestError(f"{path}: field 'root' must be a string (the scene root's path), not {_kind(m['root'])}")
    for key in _OBJECTS:
        if m.get(key) is not None and not isinstance(m[key], dict):
            raise ManifestError(f"{path}: field '{key}' must be an object, not {_kind(m[key])}")
    for key, types in _MEMORY_TYPES.items():
        v = (m.get("memory") or {}).get(key)
        if v is not None and (not isinstance(v, types) or isinstance(v, bool)):
            raise ManifestError(f"{path}: field 'memory.{key}' must be {_kind(types[0]())}, not {_kind(v)}")
    for scan, n in ((m.get("memory") or {}).get("frames") or {}).items():
        if not isinstance(n, int) or isinstance(n, bool) or n < 0:
            raise ManifestError(f"{path}: field 'memory.frames.{scan}' must be a frame count, not {n!r}")
    return m


def read_manifest(bench: str | Path) -> dict[str, Any]:
    """``BENCH/manifest.json``, checked (``check_manifest``); ``FileNotFoundError`` when absent."""
    path = Path(bench) / MANIFEST
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: benchmark manifest not found (is {Path(bench)} a benchmark root?)") \
            from None
    except (OSError, UnicodeDecodeError) as e:
        raise ManifestError(f"{path}: cannot read ({getattr(e, 'strerror', None) or e})") from None
    try:
        m = json.loads(text)
    except json.JSONDecodeError as e:
        raise ManifestError(f"{path}: invalid JSON ({e.msg}, line {e.lineno})") from None
    return check_manifest(path, m)


def scene_root(bench: str | Path, manifest: dict[str, Any]) -> Path:
    """The scene root the manifest names (field ``root``, relative to ``bench`` unless absolute)."""
    if "root" not in manifest:
        raise ManifestError(f"{Path(bench) / MANIFEST}: missing field 'root' (scene root)")
    root = Path(manifest["root"])
    return root if root.is_absolute() else Path(bench) / root
