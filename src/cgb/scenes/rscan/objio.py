"""Wavefront OBJ (+ MTL) reading and writing for scan meshes.

The reader handles what scan meshes use: ``v x y z [r g b]``, ``vt u v``,
``f`` with ``v``, ``v/vt``, ``v//vn`` or ``v/vt/vn`` corners (polygons are fan
triangulated), ``mtllib`` and one textured material (``map_Kd``). Texture
indices may differ from vertex indices, so UVs come back per face corner.
Numbers are parsed in bulk with numpy, not line by line.
"""

from __future__ import annotations

import io
import re
import warnings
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


_ROWS = {k: re.compile(rf"^{k}[ \t]([^\n]*)", re.M) for k in ("v", "vt", "f", "mtllib")}


def _numbers(rows: list[str], path: Path, field: str, dtype: type = np.float64) -> np.ndarray:
    joined = " ".join(rows)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # partial parse is detected below
        try:
            vals = np.fromstring(joined, dtype=dtype, sep=" ")
        except ValueError:  # newer numpy raises instead of warning
            vals = np.empty(0)
    if len(vals) != len(joined.split()):
        raise DatasetError(path, field, "non-numeric value")
    return vals


def _check_index(idx: np.ndarray, count: int, path: Path, field: str) -> np.ndarray:
    """One-based (or negative, relative) OBJ indices -> zero-based int32, range-checked."""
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
    v_rows, vt_rows, f_rows, mtl = (_ROWS[k].findall(text) for k in ("v", "vt", "f", "mtllib"))
    mtllib = mtl[0].strip() if mtl else None
    if not v_rows:
        raise DatasetError(path, "v", "no vertices")
    if not f_rows:
        raise DatasetError(path, "f", "no faces")

    ncol = len(v_rows[0].split())
    vals = _numbers(v_rows, path, "v")
    if ncol not in (3, 4, 6, 7) or len(vals) != ncol * len(v_rows):
        raise DatasetError(path, "v", "vertex lines must all have 3 (x y z) or 6 (x y z r g b) numbers")
    table = vals.reshape(len(v_rows), ncol)
    if not np.all(np.isfinite(table)):
        row = int(np.flatnonzero(~np.all(np.isfinite(table), axis=1))[0])
        raise DatasetError(path, "v", f"non-finite number (nan/inf) in vertex {row + 1}: {v_rows[row]!r:.60}")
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
        if not np.all(np.isfinite(vt_vals)):
            raise DatasetError(path, "vt", "non-finite texture coordinate (nan/inf)")
        uv_table = vt_vals.reshape(len(vt_rows), vt_cols)[:, :2].astype(np.float32)

    v_idx, vt_idx, tri_corner = _face_indices(f_rows, path)
    faces = _check_index(v_idx, len(vertices), path, "f")[tri_corner]
    face_uv = None
    if uv_table is not None and vt_idx is not None:
        face_uv = uv_table[_check_index(vt_idx, len(uv_table), path, "f (vt)")[tri_corner]]
    return ObjData(vertices, faces.astype(np.int32), colors, face_uv, mtllib)


def _face_indices(f_rows: list[str], path: Path) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """Per corner vertex and texture indices (raw, one-based) and (T, 3) corners of each triangle."""
    first = f_rows[0].split()[0]
    k = first.count("/") + 1
    if "//" not in first:
        # Fast path: all triangles with uniform corners (v, v/vt or v/vt/vn).
        flat = _numbers([r.replace("/", " ") for r in f_rows], path, "f", np.int64)
        if len(flat) == 3 * k * len(f_rows) and all(len(r.split()) == 3 for r in f_rows[:: max(1, len(f_rows) // 64)]):
            table = flat.reshape(-1, k)
            return table[:, 0], (table[:, 1] if k > 1 else None), np.arange(len(table)).reshape(-1, 3)
    # General path: polygons (fan triangulated) and mixed corner styles.
    v_idx, vt_idx, tris = [], [], []
    for r in f_rows:
        corners = r.split()
        if len(corners) < 3:
            raise DatasetError(path, "f", f"a face has fewer than 3 corners: {r!r}")
        start = len(v_idx)
        for c in corners:
            parts = c.split("/")
            try:
                v_idx.append(int(parts[0]))
                vt_idx.append(int(parts[1]) if len(parts) > 1 and parts[1] else 0)
            except ValueError as e:
                raise DatasetError(path, "f", f"non-integer index in {r!r}") from e
        tris.extend((start, start + j, start + j + 1) for j in range(1, len(corners) - 1))
    vt = np.asarray(vt_idx, dtype=np.int64)
    if np.any(vt == 0) and not np.all(vt == 0):
        raise DatasetError(path, "f", "some faces have texture indices and some do not")
    return np.asarray(v_idx, dtype=np.int64), (None if np.all(vt == 0) else vt), np.asarray(tris, dtype=np.int64)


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
