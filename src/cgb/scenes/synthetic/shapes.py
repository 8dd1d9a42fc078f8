"""Parametric mesh primitives with flat, baked shading for synthetic rooms.

A ``MeshBuilder`` collects boxes, frusta, lathes, superellipsoids and
subdivided planes. Every flat face gets its own vertices, each carrying its
face's unit normal, so that shading baked into vertex colours is constant per
face: two sides of a box differ in brightness and a rendered image has depth
cues without any lighting in the renderer. Winding is counter-clockwise seen
from outside (the normal points out).

A ``Shape`` is one object's mesh in its *local* frame: origin at the centre of
its footprint, z = 0 at its bottom, front facing local +x. It also lists its
``Surface`` rectangles, on which other objects can rest.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

#: Key light (unit vector towards the light), from above and to one side.
LIGHT_KEY = np.array([0.35, 0.55, 0.76]) / np.linalg.norm([0.35, 0.55, 0.76])
#: Fill light from the opposite side, so no two box faces look the same.
LIGHT_FILL = np.array([-0.6, -0.3, 0.25]) / np.linalg.norm([-0.6, -0.3, 0.25])
AMBIENT, KEY, FILL = 0.42, 0.50, 0.20

Color = Sequence[float]


def shade(colors: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Base colours (N, 3) uint8 lit by the fixed lights through unit normals (N, 3) -> (N, 3) uint8."""
    n = np.asarray(normals, dtype=np.float64)
    f = AMBIENT + KEY * np.clip(n @ LIGHT_KEY, 0, None) + FILL * np.clip(n @ LIGHT_FILL, 0, None)
    out = np.asarray(colors, dtype=np.float64) * f[:, None]
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v)
    return v / n if n > 1e-12 else np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class Surface:
    """A horizontal rectangle of a shape's local frame that other objects may rest on."""

    x0: float
    x1: float
    y0: float
    y1: float
    z: float
    """Height of the surface above the shape's bottom, metres."""
    clearance: float = 1.0
    """Free height above the surface (below the next shelf board), metres."""

    def shifted(self, dx: float, dy: float, dz: float) -> Surface:
        return Surface(self.x0 + dx, self.x1 + dx, self.y0 + dy, self.y1 + dy, self.z + dz, self.clearance)


@dataclass(eq=False)
class Shape:
    """An object's mesh in its local frame (front = +x, bottom at z = 0)."""

    category: str
    vertices: np.ndarray
    """(V, 3) float64 local positions, metres."""
    faces: np.ndarray
    """(F, 3) int32."""
    colors: np.ndarray
    """(V, 3) uint8 base (unlit) colour."""
    normals: np.ndarray
    """(V, 3) float64 unit normal of each vertex's face."""
    surfaces: tuple[Surface, ...] = ()
    size: np.ndarray = field(init=False)
    """(3,) extents along local x, y, z, metres."""

    def __post_init__(self) -> None:
        lo, hi = self.vertices.min(axis=0), self.vertices.max(axis=0)
        shift = np.array([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
        self.vertices = self.vertices + shift
        self.surfaces = tuple(s.shifted(*shift) for s in self.surfaces)
        self.size = hi - lo

    @property
    def n_faces(self) -> int:
        return len(self.faces)


class MeshBuilder:
    """Accumulates flat-shaded primitives; ``build`` returns a ``Shape``."""

    def __init__(self, segments: int = 16) -> None:
        self.segments = max(6, int(segments))
        """Default number of facets around round primitives."""
        self._v: list[np.ndarray] = []
        self._f: list[np.ndarray] = []
        self._c: list[np.ndarray] = []
        self._n: list[np.ndarray] = []
        self._count = 0
        self.surfaces: list[Surface] = []

    # -- low level -------------------------------------------------------------
    def _add(self, verts: np.ndarray, faces: np.ndarray, color: Color, normals: np.ndarray) -> None:
        verts = np.asarray(verts, dtype=np.float64).reshape(-1, 3)
        self._v.append(verts)
        self._f.append(np.asarray(faces, dtype=np.int64).reshape(-1, 3) + self._count)
        col = np.asarray(color, dtype=np.float64)
        self._c.append(np.broadcast_to(col, verts.shape).copy() if col.ndim == 1 else col.reshape(-1, 3))
        self._n.append(np.asarray(normals, dtype=np.float64).reshape(-1, 3))
        self._count += len(verts)

    def quads(self, quads: np.ndarray, color: Color | np.ndarray) -> None:
        """Add flat quads (Q, 4, 3) given counter-clockwise from outside; colour (3,) or (Q, 3)."""
        q = np.asarray(quads, dtype=np.float64).reshape(-1, 4, 3)
        n = np.cross(q[:, 2] - q[:, 0], q[:, 3] - q[:, 1])  # diagonals: robust for degenerate quads
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        base = np.arange(len(q))[:, None] * 4
        faces = np.concatenate([base + [0, 1, 2], base + [0, 2, 3]], axis=1).reshape(-1, 3)
        col = np.asarray(color, dtype=np.float64)
        col = np.repeat(col.reshape(-1, 3), 4, axis=0) if col.ndim == 2 else col
        self._add(q.reshape(-1, 3), faces, col, np.repeat(n, 4, axis=0))

    def fan(self, center: np.ndarray, ring: np.ndarray, color: Color) -> None:
        """A flat polygon: triangles (center, ring[i], ring[i+1]), ring CCW seen from outside."""
        ring = np.asarray(ring, dtype=np.float64)
        k = len(ring)
        verts = np.vstack([center, ring])
        faces = np.stack([np.zeros(k, int), 1 + np.arange(k), 1 + (np.arange(k) + 1) % k], axis=1)
        normal = _unit(np.cross(ring[0] - center, ring[k // 3] - center))
        self._add(verts, faces, color, np.tile(normal, (k + 1, 1)))

    def mark(self) -> int:
        """Number of parts added so far; pass to ``transform_since``."""
        return len(self._v)

    def transform_since(self, mark: int, rotation: np.ndarray, pivot: Sequence[float] = (0, 0, 0),
                        offset: Sequence[float] = (0, 0, 0)) -> None:
        """Rotate parts added after ``mark`` about ``pivot`` by (3, 3) ``rotation``, then shift."""
        p, t = np.asarray(pivot, float), np.asarray(offset, float)
        for i in range(mark, len(self._v)):
            self._v[i] = (self._v[i] - p) @ rotation.T + p + t
            self._n[i] = self._n[i] @ rotation.T

    # -- primitives ------------------------------------------------------------
    def box(self, lo: Sequence[float], hi: Sequence[float], color: Color,
            front: Color | None = None) -> None:
        """Axis-aligned box; ``front`` optionally colours its +x face (a screen, a door)."""
        (x0, y0, z0), (x1, y1, z1) = lo, hi
        q = np.array([
            [[x1, y0, z0], [x1, y1, z0], [x1, y1, z1], [x1, y0, z1]],  # +x
            [[x0, y1, z0], [x0, y0, z0], [x0, y0, z1], [x0, y1, z1]],  # -x
            [[x1, y1, z0], [x0, y1, z0], [x0, y1, z1], [x1, y1, z1]],  # +y
            [[x0, y0, z0], [x1, y0, z0], [x1, y0, z1], [x0, y0, z1]],  # -y
            [[x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]],  # +z
            [[x0, y1, z0], [x1, y1, z0], [x1, y0, z0], [x0, y0, z0]],  # -z
        ])
        cols = np.tile(np.asarray(color, float), (6, 1))
        if front is not None:
            cols[0] = front
        self.quads(q, cols)

    def frustum(self, cx: float, cy: float, z0: float, z1: float, r0: float, r1: float, color: Color,
                *, segments: int | None = None, bottom: bool = True, top: bool = True,
                top_color: Color | None = None) -> None:
        """Vertical truncated cone (cylinder when r0 == r1) with optional caps."""
        self.lathe(cx, cy, [(r0, z0), (r1, z1)], color, segments=segments, bottom=bottom, top=top,
                   top_color=top_color)

    def lathe(self, cx: float, cy: float, profile: Sequence[tuple[float, float]], color: Color, *,
              segments: int | None = None, bottom: bool = True, top: bool = True,
              top_color: Color | None = None) -> None:
        """Surface of revolution about a vertical axis; ``profile`` = (radius, z) bottom to top."""
        n = segments or self.segments
        a = np.linspace(0, 2 * np.pi, n, endpoint=False)
        cs, sn = np.cos(a), np.sin(a)
        rings = [np.stack([cx + r * cs, cy + r * sn, np.full(n, z)], axis=1) for r, z in profile]
        for lo, hi in zip(rings[:-1], rings[1:], strict=True):
            q = np.stack([lo, np.roll(lo, -1, axis=0), np.roll(hi, -1, axis=0), hi], axis=1)
            self.quads(q, color)
        (rb, zb), (rt, zt) = profile[0], profile[-1]
        if bottom and rb > 1e-6:
            self.fan(np.array([cx, cy, zb]), rings[0][::-1], color)
        if top and rt > 1e-6:
            self.fan(np.array([cx, cy, zt]), rings[-1], top_color if top_color is not None else color)

    def blob(self, center: Sequence[float], radii: Sequence[float], color: Color, *,
             exponent: float = 1.0, segments: int | None = None) -> None:
        """Superellipsoid (exponent 1 = ellipsoid, < 1 = boxier, like a pillow)."""
        n = segments or self.segments
        m = max(4, n // 2)
        lon = np.linspace(0, 2 * np.pi, n + 1)
        lat = np.linspace(-np.pi / 2, np.pi / 2, m + 1)
        lo_g, la_g = np.meshgrid(lon, lat, indexing="ij")  # (n+1, m+1)

        def spow(x: np.ndarray) -> np.ndarray:
            return np.sign(x) * np.abs(x) ** exponent

        p = np.stack([
            radii[0] * spow(np.cos(la_g)) * spow(np.cos(lo_g)),
            radii[1] * spow(np.cos(la_g)) * spow(np.sin(lo_g)),
            radii[2] * spow(np.sin(la_g)),
        ], axis=-1) + np.asarray(center, float)
        q = np.stack([p[:-1, :-1], p[1:, :-1], p[1:, 1:], p[:-1, 1:]], axis=2).reshape(-1, 4, 3)
        self.quads(q, color)

    def grid(self, origin: Sequence[float], u: Sequence[float], v: Sequence[float], nu: int, nv: int,
             color: Color, *, jitter: float = 0.0, rng: np.random.Generator | None = None,
             block: tuple[int, int] = (1, 1), stagger: bool = False) -> None:
        """Plane subdivided into nu x nv cells facing u x v, with brightness jitter.

        Cells in one ``block`` of (along u, along v) cells share their jitter,
        drawing tiles (square blocks) or planks (long blocks, ``stagger``ed
        row by row like a wooden floor).
        """
        o, u, v = (np.asarray(x, float) for x in (origin, u, v))
        i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
        i, j = i.ravel()[:, None], j.ravel()[:, None]
        du, dv = u / nu, v / nv
        a = o + i * du + j * dv
        q = np.stack([a, a + du, a + du + dv, a + dv], axis=1)
        base = np.asarray(color, float)
        if jitter > 0 and rng is not None:
            bu, bv = max(1, block[0]), max(1, block[1])
            rows = j[:, 0] // bv
            shift = rng.integers(0, bu, size=rows.max() + 1) if stagger else np.zeros(rows.max() + 1, int)
            cols_idx = (i[:, 0] + shift[rows]) // bu
            table = rng.uniform(-jitter, jitter, size=(cols_idx.max() + 1, rows.max() + 1))
            cols = base * (1 + table[cols_idx, rows][:, None])
        else:
            cols = np.tile(base, (len(q), 1))
        self.quads(q, np.clip(cols, 0, 255))

    def surface(self, x0: float, x1: float, y0: float, y1: float, z: float, clearance: float = 1.0) -> None:
        """Declare a resting surface in the builder's frame."""
        self.surfaces.append(Surface(min(x0, x1), max(x0, x1), min(y0, y1), max(y0, y1), z, clearance))

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Vertices (V, 3) float64, faces (F, 3) int32, base colours (V, 3) uint8, normals (V, 3), as built."""
        if not self._v:
            raise ValueError("mesh builder has no geometry")
        return (np.concatenate(self._v), np.concatenate(self._f).astype(np.int32),
                np.clip(np.rint(np.concatenate(self._c)), 0, 255).astype(np.uint8), np.concatenate(self._n))

    def build(self, category: str) -> Shape:
        """The parts as a ``Shape`` (recentred: footprint centre at the origin, bottom at z = 0)."""
        if not self._v:
            raise ValueError(f"shape {category!r} has no geometry")
        v, f, c, n = self.arrays()
        return Shape(category=category, vertices=v, faces=f, colors=c, normals=n, surfaces=tuple(self.surfaces))


def rot_axis(axis: str, angle: float) -> np.ndarray:
    """(3, 3) rotation about a local axis ('x', 'y' or 'z') by ``angle`` radians."""
    c, s = math.cos(angle), math.sin(angle)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
