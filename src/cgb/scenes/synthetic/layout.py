"""Placing shapes in a rectangular room without interpenetration.

The room's interior is ``[-W/2, W/2] x [-D/2, D/2] x [0, H]`` in T_s (walls on
the x/y axes, floor at z = 0). A ``Placed`` object is a ``Shape`` with a pose
(position of its footprint centre at its bottom, yaw about z). Collisions are
tested on conservative axis-aligned boxes (the local box's corners after
rotation), so two placed objects never overlap, except an object and the
support it rests on (a book inside a shelf's box). Floor-standing objects also
avoid *keep-out* boxes (the door's swing, the robot's central start area).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field, replace

import numpy as np

from cgb.scenes.categories import category_of
from cgb.scenes.synthetic.shapes import Shape, Surface

#: Overlap (metres) along every axis below which two boxes only touch.
TOUCH = 1e-4
#: Most instances of one merged category in a room (Sr3D drops classes with more).
MAX_PER_CATEGORY = 6
#: Objects with a face to look at: on a support they face the way the support faces.
FRONT_FACING = frozenset({"clock", "monitor", "tv", "laptop", "microwave"})


@dataclass(frozen=True)
class Room:
    """A rectangular room."""

    kind: str
    width: float
    """Interior extent along x, metres."""
    depth: float
    """Interior extent along y, metres."""
    height: float
    """Floor-to-ceiling height, metres."""

    @property
    def half(self) -> np.ndarray:
        return np.array([self.width / 2, self.depth / 2])

    def wall_length(self, wall: int) -> float:
        return self.depth if wall in (0, 1) else self.width


#: Per wall (0: x = -W/2, 1: x = +W/2, 2: y = -D/2, 3: y = +D/2): the yaw that
#: turns an object's front (+x) away from the wall, into the room.
WALL_YAW = (0.0, math.pi, math.pi / 2, -math.pi / 2)


def wall_point(room: Room, wall: int, t: float, offset: float) -> tuple[float, float]:
    """Point at ``t`` along ``wall`` (its local +y direction), ``offset`` metres into the room."""
    hx, hy = room.half
    if wall == 0:
        return -hx + offset, t
    if wall == 1:
        return hx - offset, -t
    if wall == 2:
        return -t, -hy + offset
    return t, hy - offset


@dataclass(eq=False)
class Placed:
    """A shape posed in the room."""

    id: int
    shape: Shape
    x: float
    y: float
    z: float
    """Height of the shape's bottom, metres."""
    yaw: float
    """Direction of the shape's front (+x), radians CCW from +x."""
    mount: str = "floor"
    """``floor`` (stands on it), ``wall`` / ``ceiling`` (hangs there) or ``on`` (rests on ``support``)."""
    support: int | None = None
    wall: int | None = None
    """The wall it stands against or hangs on, if any."""

    @property
    def category(self) -> str:
        """The shape's label (an official 3RScan label)."""
        return self.shape.category

    @property
    def merged(self) -> str:
        """The label's merged category (``cgb.scenes.categories``)."""
        return category_of(self.shape.category)

    def matrix(self) -> np.ndarray:
        """(4, 4) local -> T_s."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        m = np.eye(4)
        m[:2, :2] = [[c, -s], [s, c]]
        m[:3, 3] = (self.x, self.y, self.z)
        return m

    def to_world(self, local: np.ndarray) -> np.ndarray:
        m = self.matrix()
        return np.asarray(local, float) @ m[:3, :3].T + m[:3, 3]

    def aabb(self) -> tuple[np.ndarray, np.ndarray]:
        """Conservative axis-aligned box (lo, hi) of the rotated local box."""
        sx, sy, sz = self.shape.size
        corners = np.array([[ix * sx / 2, iy * sy / 2, iz * sz] for ix in (-1, 1) for iy in (-1, 1)
                            for iz in (0, 1)])
        w = self.to_world(corners)
        return w.min(axis=0), w.max(axis=0)

    def surfaces(self) -> tuple[Surface, ...]:
        return self.shape.surfaces


def boxes_overlap(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]) -> bool:
    """True when two (lo, hi) boxes overlap by more than ``TOUCH`` along every axis."""
    d = np.minimum(a[1], b[1]) - np.maximum(a[0], b[0])
    return bool(np.all(d > TOUCH))


@dataclass(eq=False)
class Layout:
    """A room and the objects placed in it."""

    room: Room
    objects: dict[int, Placed] = field(default_factory=dict)
    keepouts: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    """Boxes floor-standing objects must not enter."""

    def copy(self) -> Layout:
        return Layout(self.room, {i: replace(o) for i, o in self.objects.items()}, list(self.keepouts))

    def children(self, oid: int) -> list[Placed]:
        return [o for o in self.objects.values() if o.support == oid]

    def count(self, category: str) -> int:
        """Objects whose merged category is ``category``."""
        return sum(1 for o in self.objects.values() if o.merged == category)

    def inside(self, box: tuple[np.ndarray, np.ndarray], eps: float = 1e-6) -> bool:
        hx, hy = self.room.half
        lo, hi = box
        return bool(lo[0] >= -hx - eps and hi[0] <= hx + eps and lo[1] >= -hy - eps and hi[1] <= hy + eps
                    and lo[2] >= -eps and hi[2] <= self.room.height + eps)

    def fits(self, obj: Placed, ignore: Iterable[int] = ()) -> bool:
        """Inside the room, clear of keep-outs (floor objects) and of every other object.

        An object and its support (either way round) may overlap; ``ignore``
        lists further ids not to test (the objects being moved).
        """
        box = obj.aabb()
        if not self.inside(box):
            return False
        if obj.mount == "floor" and any(boxes_overlap(box, k) for k in self.keepouts):
            return False
        skip = set(ignore) | {obj.id}
        for other in self.objects.values():
            if other.id in skip or other.id == obj.support or other.support == obj.id:
                continue
            if boxes_overlap(box, other.aabb()):
                return False
        return True

    def add(self, obj: Placed) -> Placed:
        if obj.id in self.objects:
            raise ValueError(f"object id {obj.id} placed twice")
        self.objects[obj.id] = obj
        return obj


class Placer:
    """Random placement helpers over a ``Layout``; ids come from ``next_id``."""

    def __init__(self, layout: Layout, rng: np.random.Generator, next_id: int, detail: int = 1) -> None:
        self.layout = layout
        self.rng = rng
        self.next_id = next_id
        self.detail = detail

    @property
    def room(self) -> Room:
        return self.layout.room

    def _take_id(self) -> int:
        self.next_id += 1
        return self.next_id - 1

    def allowed(self, label: str) -> bool:
        return self.layout.count(category_of(label)) < MAX_PER_CATEGORY

    def _commit(self, cand: Placed, ignore: Iterable[int] = ()) -> Placed | None:
        if not self.allowed(cand.category) or not self.layout.fits(cand, ignore):
            return None
        cand.id = self._take_id()
        return self.layout.add(cand)

    def against_wall(self, shape: Shape, *, walls: Iterable[int] | None = None, t: float | None = None,
                     z: float = 0.0, mount: str = "floor", gap: float = 0.005, tries: int = 30,
                     corner: float = 0.05) -> Placed | None:
        """Back to a wall (front into the room), at ``t`` along it or anywhere along it."""
        walls = list(walls) if walls is not None else [0, 1, 2, 3]
        sx, sy, _ = shape.size
        for _ in range(tries):
            w = int(self.rng.choice(walls))
            span = self.room.wall_length(w) / 2 - sy / 2 - corner
            if span < 0:
                continue
            tt = float(np.clip(t, -span, span)) if t is not None else float(self.rng.uniform(-span, span))
            x, y = wall_point(self.room, w, tt, sx / 2 + gap)
            placed = self._commit(Placed(0, shape, x, y, z, WALL_YAW[w], mount=mount, wall=w))
            if placed is not None or t is not None:
                return placed
        return None

    def free(self, shape: Shape, *, yaw: float | None = None, near: tuple[float, float] | None = None,
             radius: float = 1.0, margin: float = 0.1, tries: int = 40) -> Placed | None:
        """Free-standing on the floor, anywhere or within ``radius`` of ``near``."""
        hx, hy = self.room.half - margin
        for _ in range(tries):
            if near is None:
                x, y = self.rng.uniform(-hx, hx), self.rng.uniform(-hy, hy)
            else:
                a, r = self.rng.uniform(0, 2 * np.pi), radius * math.sqrt(self.rng.uniform())
                x, y = near[0] + r * math.cos(a), near[1] + r * math.sin(a)
            th = float(self.rng.uniform(-np.pi, np.pi)) if yaw is None else yaw
            placed = self._commit(Placed(0, shape, float(x), float(y), 0.0, th))
            if placed is not None:
                return placed
        return None

    def at(self, shape: Shape, x: float, y: float, yaw: float, *, z: float = 0.0, mount: str = "floor",
           wall: int | None = None) -> Placed | None:
        """Exactly there, if it fits."""
        return self._commit(Placed(0, shape, float(x), float(y), z, float(yaw), mount=mount, wall=wall))

    def on(self, shape: Shape, support: Placed, *, yaw_rel: float | None = None,
           uv: tuple[float, float] | None = None, tries: int = 25, ignore: Iterable[int] = ()) -> Placed | None:
        """Resting on one of ``support``'s surfaces (bottom exactly at the surface height).

        ``uv`` fixes the position as fractions (0..1) of the surface's x and y
        range; ``yaw_rel`` fixes the yaw relative to the support's.
        """
        cand = self.propose_on(shape, support, yaw_rel=yaw_rel, uv=uv, tries=tries, ignore=ignore)
        if cand is None:
            return None
        cand.id = self._take_id()
        return self.layout.add(cand)

    def propose_on(self, shape: Shape, support: Placed, *, yaw_rel: float | None = None,
                   uv: tuple[float, float] | None = None, tries: int = 25, ignore: Iterable[int] = (),
                   oid: int = 0) -> Placed | None:
        """A fitting pose on ``support`` for object ``oid`` without adding it (see ``on``)."""
        if oid == 0 and not self.allowed(shape.category):
            return None
        surfaces = [s for s in support.surfaces() if s.clearance >= shape.size[2]]
        if not surfaces:
            return None
        sx, sy, _ = shape.size
        for _ in range(tries):
            s = surfaces[int(self.rng.integers(len(surfaces)))]
            if yaw_rel is not None:
                rel = yaw_rel
            elif shape.category in FRONT_FACING:
                rel = float(self.rng.uniform(-0.3, 0.3))
            else:
                rel = float(self.rng.integers(4)) * np.pi / 2 + float(self.rng.uniform(-0.35, 0.35))
            c, sn = abs(math.cos(rel)), abs(math.sin(rel))
            ex, ey = c * sx / 2 + sn * sy / 2, sn * sx / 2 + c * sy / 2
            if s.x1 - s.x0 < 2 * ex or s.y1 - s.y0 < 2 * ey:
                continue
            fu, fv = uv if uv is not None else (self.rng.uniform(), self.rng.uniform())
            u = s.x0 + ex + fu * (s.x1 - s.x0 - 2 * ex)
            v = s.y0 + ey + fv * (s.y1 - s.y0 - 2 * ey)
            x, y, z = support.to_world(np.array([u, v, s.z]))
            cand = Placed(oid, shape, float(x), float(y), float(z), support.yaw + rel, mount="on",
                          support=support.id)
            if self.layout.fits(cand, ignore):
                return cand
            if uv is not None:
                return None
        return None
