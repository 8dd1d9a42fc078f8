"""A small, fast PLY reader and writer (numpy only; ascii and binary, either byte order).

Scalar vertex properties are read in one ``np.frombuffer`` call; triangle
faces (``property list <count> <index> vertex_indices``) too when every face
has three corners, which is what 3RScan and our writer produce.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cgb.scenes.errors import DatasetError, atomic_write

_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


@dataclass
class PlyData:
    """Elements of a PLY file: per element, property name -> array."""

    vertex: dict[str, np.ndarray] = field(default_factory=dict)
    """Vertex properties, each (V,) in the file's dtype."""
    faces: np.ndarray | None = None
    """(F, 3) int32 triangle indices, or None if the file has no faces."""
    count: int = 0
    """Number of vertices."""


@dataclass
class _Element:
    name: str
    count: int
    props: list[tuple[str, str, str | None, str | None]]  # (name, dtype, list count dtype, list item dtype)


def _parse_header(raw: bytes, path: Path) -> tuple[str, list[_Element], int]:
    end = raw.find(b"end_header")
    if not raw.startswith(b"ply") or end < 0:
        raise DatasetError(path, "header", "not a PLY file (missing 'ply' magic or 'end_header')")
    nl = raw.find(b"\n", end)
    body_start = nl + 1 if nl >= 0 else len(raw)
    fmt = ""
    elements: list[_Element] = []
    for line in raw[:end].decode("ascii", errors="replace").splitlines()[1:]:
        tok = line.split()
        if not tok or tok[0] in ("comment", "obj_info"):
            continue
        if tok[0] == "format":
            fmt = tok[1] if len(tok) > 1 else ""
        elif tok[0] == "element" and len(tok) == 3:
            if not tok[2].isdigit():  # also rejects "-5"
                raise DatasetError(path, f"element {tok[1]}", f"count must be a non-negative integer, got {tok[2]!r}")
            elements.append(_Element(tok[1], int(tok[2]), []))
        elif tok[0] == "property" and elements:
            try:
                if tok[1] == "list":
                    elements[-1].props.append((tok[4], "", _TYPES[tok[2]], _TYPES[tok[3]]))
                else:
                    elements[-1].props.append((tok[2], _TYPES[tok[1]], None, None))
            except (KeyError, IndexError) as e:
                raise DatasetError(path, "header", f"unsupported property line {line!r}") from e
        else:
            raise DatasetError(path, "header", f"unexpected header line {line!r}")
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise DatasetError(path, "format", f"unknown PLY format {fmt!r}")
    return fmt, elements, body_start


def _read_binary(buf: memoryview, el: _Element, order: str, path: Path) -> tuple[dict, np.ndarray | None, int]:
    """Read one element; returns (scalar props, triangles or None, bytes consumed)."""
    lists = [p for p in el.props if p[2] is not None]
    if not lists:
        dt = np.dtype([(n, order + t) for n, t, _, _ in el.props])
        need = dt.itemsize * el.count
        if len(buf) < need:
            raise DatasetError(path, el.name, f"truncated: {el.count} rows need {need} bytes, {len(buf)} left")
        arr = np.frombuffer(buf[:need], dtype=dt, count=el.count)
        return {n: arr[n].copy() for n in dt.names}, None, need
    if len(el.props) == 1:
        _, _, ct, it = lists[0]
        # Fast path: every face a triangle.
        dt = np.dtype([("n", order + ct), ("i", order + it, (3,))])
        need = dt.itemsize * el.count
        if len(buf) >= need:
            arr = np.frombuffer(buf[:need], dtype=dt, count=el.count)
            if el.count == 0 or np.all(arr["n"] == 3):
                return {}, arr["i"].astype(np.int32), need
    # General path: variable-length lists, one row at a time.
    pos, tris = 0, []
    data = bytes(buf)
    try:
        for _ in range(el.count):
            for _name, t, ct, it in el.props:
                if ct is None:
                    pos += np.dtype(t).itemsize
                    continue
                n = int(np.frombuffer(data, order + ct, 1, pos)[0])
                pos += np.dtype(ct).itemsize
                idx = np.frombuffer(data, order + it, n, pos)
                pos += n * np.dtype(it).itemsize
                tris.extend([idx[0], idx[k], idx[k + 1]] for k in range(1, n - 1))
    except ValueError as e:  # numpy: buffer is smaller than requested size
        raise DatasetError(path, el.name, f"truncated: data ends inside {el.count} rows") from e
    return {}, np.asarray(tris, dtype=np.int32).reshape(-1, 3), pos


def read_ply(path: str | Path) -> PlyData:
    """Read vertices (all scalar properties) and triangulated faces of a PLY file."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise DatasetError(path, "", f"cannot read file ({e.strerror or e})") from e
    fmt, elements, start = _parse_header(raw, path)
    out = PlyData()
    if fmt == "ascii":
        _read_ascii(raw[start:], elements, path, out)
    else:
        order = "<" if fmt == "binary_little_endian" else ">"
        buf = memoryview(raw)[start:]
        for el in elements:
            props, tris, used = _read_binary(buf, el, order, path)
            buf = buf[used:]
            if el.name == "vertex":
                out.vertex, out.count = props, el.count
            elif el.name == "face":
                out.faces = tris
    _check_finite(out, path)
    return out


def _check_finite(ply: PlyData, path: Path) -> None:
    """Positions must be finite numbers: NaN or inf would poison bounds and nearest-vertex lookups."""
    for k in ("x", "y", "z"):
        a = ply.vertex.get(k)
        if a is not None and a.dtype.kind == "f" and not np.all(np.isfinite(a)):
            bad = int(np.flatnonzero(~np.isfinite(a))[0])
            raise DatasetError(path, f"vertex {k}", f"non-finite value {a[bad]} at vertex {bad}")


def _read_ascii(body: bytes, elements: list[_Element], path: Path, out: PlyData) -> None:
    lines = body.decode("ascii", errors="replace").splitlines()
    pos = 0
    for el in elements:
        rows = lines[pos : pos + el.count]
        pos += el.count
        if len(rows) < el.count:
            raise DatasetError(path, el.name, f"truncated: expected {el.count} rows, got {len(rows)}")
        if all(p[2] is None for p in el.props):
            table = _ascii_numbers(rows, path, el.name)
            if table.size != el.count * len(el.props):
                raise DatasetError(path, el.name, f"expected {len(el.props)} numbers on each of {el.count} rows")
            table = table.reshape(el.count, len(el.props))
            props = {n: table[:, i].astype(t) for i, (n, t, _, _) in enumerate(el.props)}
            if el.name == "vertex":
                out.vertex, out.count = props, el.count
        elif el.name == "face":
            if len(el.props) == 1:  # fast path: all triangles "3 a b c"
                flat = _ascii_numbers(rows, path, el.name)
                if flat.size == 4 * el.count and np.all(flat[::4] == 3):
                    out.faces = flat.reshape(-1, 4)[:, 1:].astype(np.int32)
                    continue
            tris = []
            for j, r in enumerate(rows):
                try:
                    v = [int(x) for x in r.split()]
                    n, idx = v[0], v[1 : 1 + v[0]]
                    if n < 3 or len(idx) != n:
                        raise ValueError(f"{n} corners")
                except (ValueError, IndexError) as e:
                    raise DatasetError(path, f"face {j}", f"expected 'n i1 .. in' with n >= 3, got {r!r:.60}") from e
                tris.extend([idx[0], idx[k], idx[k + 1]] for k in range(1, n - 1))
            out.faces = np.asarray(tris, dtype=np.int32).reshape(-1, 3)


def _ascii_numbers(rows: list[str], path: Path, field: str) -> np.ndarray:
    joined = " ".join(rows)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # partial parses are caught below
        try:
            vals = np.fromstring(joined, dtype=np.float64, sep=" ")
        except ValueError:  # newer numpy raises instead of warning
            vals = np.empty(0)
    if vals.size != len(joined.split()):
        raise DatasetError(path, field, "non-numeric value in ascii rows")
    return vals


def write_ply(
    path: str | Path,
    vertex: dict[str, np.ndarray],
    faces: np.ndarray | None = None,
) -> None:
    """Write a binary little-endian PLY atomically.

    ``vertex``: property name -> (V,) array, written in the given order with
    each array's dtype; ``faces``: optional (F, 3) indices (uchar count, int).
    """
    names = list(vertex)
    n = len(next(iter(vertex.values()))) if names else 0
    inv = {v: k for k, v in _TYPES.items() if k in ("char", "uchar", "short", "ushort", "int", "uint", "float", "double")}
    dt = np.dtype([(k, "<" + np.asarray(vertex[k]).dtype.str[1:]) for k in names])
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {n}"]
    header += [f"property {inv[dt[k].str[1:]]} {k}" for k in names]
    parts = []
    table = np.empty(n, dtype=dt)
    for k in names:
        table[k] = vertex[k]
    if faces is not None:
        faces = np.asarray(faces, dtype=np.int32).reshape(-1, 3)
        header += [f"element face {len(faces)}", "property list uchar int vertex_indices"]
        ft = np.empty(len(faces), dtype=[("n", "u1"), ("i", "<i4", (3,))])
        ft["n"] = 3
        ft["i"] = faces
        parts.append(ft.tobytes())
    header.append("end_header")
    atomic_write(Path(path), ("\n".join(header) + "\n").encode("ascii") + table.tobytes() + b"".join(parts))
