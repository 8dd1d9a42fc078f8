"""3D boxes and their IoU.

``Box3D`` is axis-aligned in the standardized frame (what the benchmark scores,
as VLM-Grounder and the paper's code); ``OrientedBox`` is rotated about z (an
extra, e.g. for 3RScan's obb annotations).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True, eq=False)
class Box3D:
    """Axis-aligned 3D box in metres."""

    center: np.ndarray
    """(3,) float64 box centre, metres."""
    size: np.ndarray
    """(3,) float64 full extents along x, y, z, metres (>= 0)."""

    def __init__(self, center: Sequence[float], size: Sequence[float]) -> None:
        c = np.asarray(center, dtype=np.float64).reshape(3)
        s = np.asarray(size, dtype=np.float64).reshape(3)
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(s))):
            raise ValueError(f"Box3D: non-finite centre {c.tolist()} or size {s.tolist()}")
        if np.any(s < 0):
            raise ValueError(f"Box3D: negative size {s.tolist()}")
        c.setflags(write=False)
        s.setflags(write=False)
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "size", s)

    @classmethod
    def from_points(cls, points: np.ndarray) -> Box3D:
        """Tight box of (N, 3) points (N >= 1)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if len(p) == 0:
            raise ValueError("Box3D.from_points: no points")
        lo, hi = p.min(axis=0), p.max(axis=0)
        return cls((lo + hi) / 2, hi - lo)

    @classmethod
    def from_min_max(cls, lo: Sequence[float], hi: Sequence[float]) -> Box3D:
        lo_a, hi_a = np.asarray(lo, float), np.asarray(hi, float)
        return cls((lo_a + hi_a) / 2, hi_a - lo_a)

    @property
    def min(self) -> np.ndarray:
        """(3,) lower corner."""
        return self.center - self.size / 2

    @property
    def max(self) -> np.ndarray:
        """(3,) upper corner."""
        return self.center + self.size / 2

    @property
    def volume(self) -> float:
        """Volume in cubic metres."""
        return float(np.prod(self.size))

    def corners(self) -> np.ndarray:
        """(8, 3) float64 corners; bit i of the index picks max along axis i."""
        idx = np.arange(8)
        bits = np.stack([(idx >> i) & 1 for i in range(3)], axis=1).astype(bool)
        return np.where(bits, self.max, self.min)

    def contains(self, points: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """(N,) bool: points inside the box grown by ``margin`` metres."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        return np.all((p >= self.min - margin) & (p <= self.max + margin), axis=1)

    def to_list(self) -> list[float]:
        """[cx, cy, cz, sx, sy, sz], for JSON."""
        return [*map(float, self.center), *map(float, self.size)]

    @classmethod
    def from_list(cls, v: Sequence[float]) -> Box3D:
        if len(v) != 6:
            raise ValueError(f"Box3D.from_list: expected 6 numbers, got {len(v)}")
        return cls(v[:3], v[3:])

    def __repr__(self) -> str:
        c, s = self.center, self.size
        return f"Box3D(center=({c[0]:.3f}, {c[1]:.3f}, {c[2]:.3f}), size=({s[0]:.3f}, {s[1]:.3f}, {s[2]:.3f}))"


def iou_3d(a: Box3D, b: Box3D) -> float:
    """Axis-aligned 3D IoU of two boxes, in [0, 1] (0 when disjoint or both empty).

    Computed from each box's ``center`` and ``size`` alone: a subclass's own
    ``volume``, ``min`` or ``max`` never enter the score.
    """
    ca, sa = np.asarray(a.center, np.float64), np.asarray(a.size, np.float64)
    cb, sb = np.asarray(b.center, np.float64), np.asarray(b.size, np.float64)
    lo = np.maximum(ca - sa / 2, cb - sb / 2)
    hi = np.minimum(ca + sa / 2, cb + sb / 2)
    inter = float(np.prod(np.clip(hi - lo, 0, None)))
    union = float(np.prod(sa)) + float(np.prod(sb)) - inter
    return min(1.0, inter / union) if union > 0 else 0.0  # min: rounding of identical boxes


class InvalidBox(TypeError, ValueError):
    """A method's answer that is not a box the benchmark can score (a wrong type, or bad numbers)."""


def _numbers(obj: Any, name: str) -> np.ndarray:
    try:
        return np.array(getattr(obj, name), dtype=np.float64).reshape(3)
    except Exception as e:  # a property that raises, a shape that is not 3, text
        raise InvalidBox(f"the box's {name} is not 3 numbers ({type(e).__name__}: {e})") from None


def scored_box(obj: Any) -> Box3D | None:
    """The box the benchmark scores for a method's answer: a fresh ``Box3D`` of its numbers.

    ``None`` (no answer) stays None. Anything else must be a ``Box3D`` (a
    subclass is read for its ``center`` and ``size`` only, as plain floats:
    nothing else of it is kept), with finite numbers and no negative size,
    else ``InvalidBox`` says what is wrong. A box with a zero side (a point
    or a flat box) is a valid answer: it has no volume, so it scores IoU 0.
    """
    if obj is None:
        return None
    if not isinstance(obj, Box3D):
        kind = type(obj)
        raise InvalidBox(f"the answer is a {kind.__module__}.{kind.__qualname__}, not a cgb.geometry.Box3D "
                         "(or None for no answer)")
    c, s = _numbers(obj, "center"), _numbers(obj, "size")
    if not (np.all(np.isfinite(c)) and np.all(np.isfinite(s))):
        raise InvalidBox(f"the box has non-finite numbers: center {c.tolist()}, size {s.tolist()}")
    if np.any(s < 0):
        raise InvalidBox(f"the box has a negative size {s.tolist()}")
    return Box3D([float(v) for v in c], [float(v) for v in s])


@dataclass(frozen=True, eq=False)
class OrientedBox:
    """Box rotated about the z axis."""

    center: np.ndarray
    """(3,) centre, metres."""
    size: np.ndarray
    """(3,) extents along the box's own axes (local x, local y, z), metres."""
    yaw: float
    """Rotation of the local x axis from world +x, radians CCW."""

    def __init__(self, center: Sequence[float], size: Sequence[float], yaw: float) -> None:
        object.__setattr__(self, "center", np.asarray(center, dtype=np.float64).reshape(3))
        object.__setattr__(self, "size", np.asarray(size, dtype=np.float64).reshape(3))
        object.__setattr__(self, "yaw", float(yaw))

    def footprint(self) -> np.ndarray:
        """(4, 2) CCW corners of the top-view rectangle."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        hx, hy = self.size[0] / 2, self.size[1] / 2
        local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        rot = np.array([[c, -s], [s, c]])
        return local @ rot.T + self.center[:2]

    @property
    def volume(self) -> float:
        return float(np.prod(self.size))

    def aligned(self) -> Box3D:
        """The axis-aligned box that encloses this one."""
        fp = self.footprint()
        lo = np.r_[fp.min(axis=0), self.center[2] - self.size[2] / 2]
        hi = np.r_[fp.max(axis=0), self.center[2] + self.size[2] / 2]
        return Box3D.from_min_max(lo, hi)


def polygon_area(poly: np.ndarray) -> float:
    """Area of a simple polygon given as (N, 2) vertices (shoelace formula)."""
    if len(poly) < 3:
        return 0.0
    x, y = poly[:, 0], poly[:, 1]
    return float(abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))) / 2)


def clip_convex(subject: np.ndarray, clip: np.ndarray) -> np.ndarray:
    """Intersection of two convex CCW polygons (Sutherland-Hodgman); (M, 2), maybe empty."""
    out = [p for p in np.asarray(subject, float)]
    clip = np.asarray(clip, float)
    for i in range(len(clip)):
        a, b = clip[i], clip[(i + 1) % len(clip)]
        inp, out = out, []
        if not inp:
            break
        edge = b - a

        def inside(p: np.ndarray, a: np.ndarray = a, edge: np.ndarray = edge) -> bool:
            return edge[0] * (p[1] - a[1]) - edge[1] * (p[0] - a[0]) >= -1e-12

        for j in range(len(inp)):
            cur, prev = inp[j], inp[j - 1]
            cin, pin = inside(cur), inside(prev)
            if cin != pin:
                d = cur - prev
                denom = edge[0] * d[1] - edge[1] * d[0]
                if abs(denom) > 1e-15:
                    # Solve cross(edge, prev + t d - a) = 0 for t.
                    t = -(edge[0] * (prev[1] - a[1]) - edge[1] * (prev[0] - a[0])) / denom
                    out.append(prev + t * d)
            if cin:
                out.append(cur)
    return np.array(out).reshape(-1, 2)


def iou_oriented(a: OrientedBox, b: OrientedBox) -> float:
    """3D IoU of two boxes rotated about z: footprint intersection times z overlap."""
    inter_2d = polygon_area(clip_convex(a.footprint(), b.footprint()))
    za = (a.center[2] - a.size[2] / 2, a.center[2] + a.size[2] / 2)
    zb = (b.center[2] - b.size[2] / 2, b.center[2] + b.size[2] / 2)
    dz = max(0.0, min(za[1], zb[1]) - max(za[0], zb[0]))
    inter = inter_2d * dz
    union = a.volume + b.volume - inter
    return inter / union if union > 0 else 0.0
