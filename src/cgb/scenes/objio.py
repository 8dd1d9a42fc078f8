"""Wavefront OBJ (+ MTL) reading and writing for scan meshes.

The reader handles what scan meshes use: ``v x y z [r g b]``, ``vt u v``,
``f`` with ``v``, ``v/vt``, ``v//vn`` or ``v/vt/vn`` corners (polygons are fan
triangulated), ``mtllib`` and one textured material (``map_Kd``). Texture
indices may differ from vertex indices, so UVs come back per face corner.
Numbers are parsed in bulk with numpy, not line by line.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cgb.scenes.errors import DatasetError, atomic_write


@dataclass
class ObjData:
    """Geometry of an OBJ file in the file's coordinates."""

    vertices: np.ndarray
    """(V, 3) float64 positions."""
    faces: np.ndarray
    """(F, 3) int32 zero-based vertex indices."""
    colors: np.ndarray | None
    """(V, 3) uint8 RGB from ``v x y z r g b`` lines (floats 0..1 or 0..255), or None."""
    face_uv: np.ndarray | None
    """(F, 3, 2) float32 texture coordinates per face corner, or None."""
    mtllib: str | None
    """Material library file named by ``mtllib``, if any."""


def _numbers(rows: list[str], path: Path, field: str) -> np.ndarray:
    try:
        return np.array(" ".join(rows).split(), dtype=np.float64)
    except ValueError as e:
        raise DatasetError(path, field, f"non-numeric value ({e})") from e


def _index(tokens: np.ndarray, count: int, path: Path, field: str) -> np.ndarray:
    """One-based (or negative, relative) OBJ indices -> zero-based int32, range-checked."""
    try:
        idx = tokens.astype(np.int64)
    except ValueError as e:
        raise DatasetError(path, field, f"non-integer index ({e})") from e
    idx = np.where(idx < 0, idx + count, idx - 1)
    if len(idx) and (idx.min() < 0 or idx.max() >= count):
        raise DatasetError(path, field, f"index out of range 1..{count}")
    return idx.astype(np.int32)


def read_obj(path: str | Path) -> ObjData:
    """Parse an OBJ mesh; raises ``DatasetError`` naming the file and field."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as e:
        raise DatasetError(path, "", f"cannot read file ({e.strerror or e})") from e
    lines = text.splitlines()
    v_rows = [ln[2:] for ln in lines if ln.startswith("v ")]
    vt_rows = [ln[3:] for ln in lines if ln.startswith("vt ")]
    f_rows = [ln[2:].split() for ln in lines if ln.startswith("f ")]
    mtllib = next((ln.split(maxsplit=1)[1].strip() for ln in lines if ln.startswith("mtllib ")), None)
    if not v_rows:
        raise DatasetError(path, "v", "no vertices")
    if not f_rows:
        raise DatasetError(path, "f", "no faces")

    ncol = len(v_rows[0].split())
    vals = _numbers(v_rows, path, "v")
    if ncol not in (3, 4, 6, 7) or len(vals) != ncol * len(v_rows):
        raise DatasetError(path, "v", "vertex lines must all have 3 (x y z) or 6 (x y z r g b) numbers")
    table = vals.reshape(len(v_rows), ncol)
    vertices = table[:, :3].copy()
    colors = None
    if ncol >= 6:
        rgb = table[:, ncol - 3 :]
        scale = 255.0 if rgb.max() <= 1.0 else 1.0
        colors = np.clip(np.rint(rgb * scale), 0, 255).astype(np.uint8)

    uv_table = None
    if vt_rows:
        vt_cols = len(vt_rows[0].split())
        vt_vals = _numbers(vt_rows, path, "vt")
        if vt_cols < 2 or len(vt_vals) != vt_cols * len(vt_rows):
            raise DatasetError(path, "vt", "texture lines must all have the same 2 or 3 numbers")
        uv_table = vt_vals.reshape(len(vt_rows), vt_cols)[:, :2].astype(np.float32)

    nv = len(vertices)
    corners = np.array([len(r) for r in f_rows])
    if np.any(corners < 3):
        raise DatasetError(path, "f", "a face has fewer than 3 corners")
    if np.all(corners == 3):
        flat = [c for r in f_rows for c in r]
        tri_corner = np.arange(len(flat)).reshape(-1, 3)
    else:  # fan-triangulate polygons
        flat, tris, start = [], [], 0
        for r in f_rows:
            flat.extend(r)
            tris.extend((start, start + k, start + k + 1) for k in range(1, len(r) - 1))
            start += len(r)
        tri_corner = np.asarray(tris, dtype=np.int64)
    parts = np.char.partition(np.asarray(flat), "/")  # (C, 3): v, '/', rest
    v_idx = _index(parts[:, 0], nv, path, "f")
    faces = v_idx[tri_corner]

    face_uv = None
    if uv_table is not None:
        rest = np.char.partition(parts[:, 2], "/")[:, 0]  # the vt part, '' when absent
        if np.all(rest != ""):
            vt_idx = _index(rest, len(uv_table), path, "f (vt)")
            face_uv = uv_table[vt_idx[tri_corner]]
        elif np.any(rest != ""):
            raise DatasetError(path, "f", "some faces have texture indices and some do not")
    return ObjData(vertices, faces.astype(np.int32), colors, face_uv, mtllib)


def read_mtl_texture(mtl_path: Path) -> str | None:
    """File name of the first ``map_Kd`` texture in an MTL file, or None."""
    try:
        text = mtl_path.read_text(encoding="utf-8", errors="replace")
    except OSError as e:
        raise DatasetError(mtl_path, "", f"cannot read file ({e.strerror or e})") from e
    for ln in text.splitlines():
        tok = ln.strip().split()
        if len(tok) >= 2 and tok[0] == "map_Kd":
            return tok[-1]  # options (-s, -o ...) come before the name
    return None


def write_obj(
    path: str | Path,
    vertices: np.ndarray,
    faces: np.ndarray,
    *,
    colors: np.ndarray | None = None,
    face_uv: np.ndarray | None = None,
    mtllib: str | None = None,
    material: str = "material_0",
) -> None:
    """Write an OBJ atomically.

    ``vertices`` (V, 3) metres; ``faces`` (F, 3) zero-based; ``colors`` (V, 3)
    uint8 written as ``v x y z r g b`` with r g b floats in 0..1; ``face_uv``
    (F, 3, 2) written as one ``vt`` per face corner with ``f v/vt`` corners.
    """
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3) + 1
    buf = io.StringIO()
    if mtllib:
        buf.write(f"mtllib {mtllib}\n")
    if colors is not None:
        c = np.asarray(colors, dtype=np.float64).reshape(-1, 3) / 255.0
        np.savetxt(buf, np.hstack([v, c]), fmt="v %.6f %.6f %.6f %.4f %.4f %.4f")
    else:
        np.savetxt(buf, v, fmt="v %.6f %.6f %.6f")
    if face_uv is not None:
        uv = np.asarray(face_uv, dtype=np.float64).reshape(-1, 2)
        np.savetxt(buf, uv, fmt="vt %.6f %.6f")
        if mtllib:
            buf.write(f"usemtl {material}\n")
        t = np.arange(1, len(uv) + 1).reshape(-1, 3)
        np.savetxt(buf, np.stack([f, t], axis=2).reshape(-1, 6), fmt="f %d/%d %d/%d %d/%d")
    else:
        np.savetxt(buf, f, fmt="f %d %d %d")
    atomic_write(Path(path), buf.getvalue())
