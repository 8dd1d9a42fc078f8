"""Room recipes: what furnishes a bedroom, a living room, an office, a kitchen, a dining room.

Each recipe places fixtures first (door, windows with curtains and
radiators), then large furniture against walls, then groups (chairs round a
table), then small objects on surfaces and pictures on walls. Counts are
random within ranges so that some classes occur once (anchors) and others
two to six times (distractors).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from cgb.scenes.synthetic import decor, furniture, props
from cgb.scenes.synthetic.layout import Layout, Placed, Placer, Room
from cgb.scenes.synthetic.shapes import Shape

BUILDERS: dict[str, Callable[..., Shape]] = {**furniture.BUILDERS, **props.BUILDERS, **decor.BUILDERS}

#: Room kind -> ((width range), (depth range)), metres.
ROOM_SIZES = {
    "bedroom": ((3.4, 5.0), (3.6, 5.5)),
    "living room": ((4.5, 6.0), (4.8, 7.0)),
    "office": ((3.8, 6.0), (3.8, 6.0)),
    "kitchen": ((3.2, 5.0), (3.4, 5.2)),
    "dining room": ((3.8, 5.5), (4.0, 6.0)),
}
KINDS = tuple(ROOM_SIZES)

#: Small objects that may rest on surfaces, by room kind (for furnishing and for rescans).
SMALL = {
    "bedroom": ("book", "cup", "lamp", "box", "bottle", "vase", "plant", "candle", "teddy bear"),
    "living room": ("book", "cup", "vase", "bowl", "plant", "box", "bottle", "candle"),
    "office": ("book", "cup", "box", "plant", "bottle", "laptop", "bag"),
    "kitchen": ("cup", "bowl", "bottle", "vase", "plant", "box", "kettle"),
    "dining room": ("cup", "bowl", "bottle", "vase", "plant", "book", "candle"),
}
#: Floor objects a rescan may bring in.
FLOOR_ADDS = ("box", "trash can", "plant", "chair", "stool")


class Furnisher(Placer):
    """A ``Placer`` that also builds the shapes it places."""

    def make(self, category: str, **kw: object) -> Shape:
        if category in ("plant", "lamp") and "floor" not in kw:
            kw["floor"] = False
        if category == "book" and "lying" not in kw:
            kw["lying"] = bool(self.rng.uniform() < 0.3)
        if category == "box" and "small" not in kw:
            kw["small"] = True
        return BUILDERS[category](self.rng, self.detail, **kw)

    def chance(self, p: float) -> bool:
        return bool(self.rng.uniform() < p)

    def n(self, lo: int, hi: int) -> int:
        return int(self.rng.integers(lo, hi + 1))

    # -- fixtures --------------------------------------------------------------
    def door(self) -> Placed | None:
        """The room's door, with a keep-out box in front of it for its swing."""
        shape = self.make("door")
        d = self.against_wall(shape, mount="wall", corner=0.15, gap=0.0)
        if d is not None:  # keep the swing in front of the door free
            inward = np.array([math.cos(d.yaw), math.sin(d.yaw)])
            ext = np.abs(np.round(inward))
            reach = ext * 0.55 + (1 - ext) * (shape.size[1] / 2 + 0.1)
            c = np.array([d.x, d.y]) + inward * 0.55
            self.layout.keepouts.append((np.r_[c - reach, 0.0], np.r_[c + reach, self.room.height]))
        return d

    def windows(self, n: int) -> list[Placed]:
        """Up to ``n`` windows, each maybe with a radiator below and curtains either side."""
        out: list[Placed] = []
        for _ in range(n):
            z = float(self.rng.uniform(0.85, 1.0))
            height = min(1.4, self.room.height - z - 0.35)
            win = self.against_wall(self.make("window", height=height), z=z, mount="wall", gap=0.0, corner=0.5)
            if win is None:
                continue
            out.append(win)
            w, t = win.wall or 0, _along(self.room, win)
            if self.chance(0.7):
                rad = self.make("radiator")
                self.against_wall(rad, walls=[w], t=t, gap=0.04)
            if self.chance(0.6):
                ch = self.room.height - 0.2
                for side in (-1, 1):
                    cur = self.make("curtain", height=ch - 0.06)
                    tc = t + side * (win.shape.size[1] / 2 + cur.size[1] / 2 + 0.03)
                    self.against_wall(cur, walls=[w], t=tc, z=0.03, mount="wall", gap=0.0)
        return out

    def wall_art(self, n_pictures: int, clock: bool) -> None:
        """Pictures and maybe a clock anywhere on the walls where they fit."""
        for _ in range(n_pictures):
            pic = self.make("picture")
            z = float(self.rng.uniform(1.15, max(1.2, self.room.height - 0.5 - pic.size[2])))
            self.against_wall(pic, z=z, mount="wall", gap=0.0, tries=20)
        if clock:
            c = self.make("clock")
            self.against_wall(c, z=float(self.rng.uniform(1.7, self.room.height - 0.5)), mount="wall", gap=0.0)

    def picture_above(self, p: Placed | None) -> Placed | None:
        """A picture on the wall centred above furniture standing against it (a sofa, a bed)."""
        return self.hang_above(self.make("picture"), p, (0.15, 0.35), lowest=1.15)

    def hang_above(self, shape: Shape, p: Placed | None, gap: tuple[float, float], *, lowest: float = 0.0,
                   shift: float = 0.0) -> Placed | None:
        """``shape`` on the wall above ``p`` (standing against that wall), ``gap`` metres over its top.

        ``shift`` moves it along the wall from ``p``'s centre, as a share of ``p``'s width.
        """
        if p is None or p.wall is None:
            return None
        z = max(lowest, p.z + p.shape.size[2] + float(self.rng.uniform(*gap)))
        if z + shape.size[2] > self.room.height - 0.1:
            return None
        t = _along(self.room, p) + shift * p.shape.size[1]
        return self.against_wall(shape, walls=[p.wall], t=t, z=z, mount="wall", gap=0.0)

    def ceiling_light(self, x: float, y: float) -> Placed | None:
        """A pendant light hanging from the ceiling at (x, y)."""
        shape = self.make("ceiling light")
        return self.at(shape, x, y, float(self.rng.uniform(-np.pi, np.pi)),
                       z=self.room.height - float(shape.size[2]), mount="ceiling")

    # -- groups ----------------------------------------------------------------
    def scatter(self, categories: tuple[str, ...], supports: list[Placed | None], n: int) -> list[Placed]:
        """Up to ``n`` small objects on random supports (``None`` entries, not placed, are skipped)."""
        out: list[Placed] = []
        supports = [s for s in supports if s is not None]
        if not supports:
            return out
        for _ in range(n):
            cat = categories[int(self.rng.integers(len(categories)))]
            sup = supports[int(self.rng.integers(len(supports)))]
            p = self.on(self.make(cat), sup)
            if p is not None:
                out.append(p)
        return out

    def group_on(self, category: str, support: Placed | None, n: int, **kw: object) -> list[Placed]:
        """``n`` instances of one class on the same support (books on a shelf, cups on a table)."""
        out: list[Placed] = []
        if support is None:
            return out
        for _ in range(n):
            p = self.on(self.make(category, **kw), support, yaw_rel=0.0 if category == "book" else None)
            if p is not None:
                out.append(p)
        return out

    def chairs_around(self, table: Placed, n: int, category: str = "chair") -> list[Placed]:
        """Chairs facing the table, on its long sides first, then its ends."""
        out: list[Placed] = []
        sx, sy, _ = table.shape.size
        slots: list[tuple[float, float, float]] = []  # local (u, v, chair yaw relative to table)
        per_side = max(1, int(sy // 0.6))
        for side in (-1, 1):
            for k in range(per_side):
                v = -sy / 2 + (k + 0.5) * sy / per_side
                slots.append((side * (sx / 2 + 0.3), v, math.pi if side > 0 else 0.0))
        for side in (-1, 1):
            slots.append((0.0, side * (sy / 2 + 0.3), -side * math.pi / 2))
        order = self.rng.permutation(len(slots))
        for i in order:
            if len(out) >= n:
                break
            u, v, rel = slots[i]
            shape = self.make(category)
            pull = shape.size[0] / 2 - 0.28 + float(self.rng.uniform(0.02, 0.12))
            du, dv = (np.sign(u) * pull, 0.0) if u != 0 else (0.0, np.sign(v) * pull)
            x, y, _ = table.to_world(np.array([u + du, v + dv, 0.0]))
            yaw = table.yaw + rel + float(self.rng.uniform(-0.15, 0.15))
            p = self.at(shape, x, y, yaw)
            if p is not None:
                out.append(p)
        return out

    def in_front(self, shape: Shape, of: Placed, gap: float, *, facing: bool = True,
                 tries: int = 8) -> Placed | None:
        """``shape`` in front of ``of`` (e.g. a chair at a desk), facing it or facing away."""
        for k in range(tries):
            jitter = 0.15 * (1 - k / tries)
            rel = float(self.rng.uniform(-jitter, jitter))
            # The rotated footprint's half depth, so that the boxes stay apart.
            half = (abs(math.cos(rel)) * shape.size[0] + abs(math.sin(rel)) * shape.size[1]) / 2
            d = of.shape.size[0] / 2 + gap + half + 0.05 * k
            x, y, _ = of.to_world(np.array([d, float(self.rng.uniform(-0.15, 0.15)) * (1 - k / tries), 0.0]))
            p = self.at(shape, x, y, of.yaw + (math.pi if facing else 0.0) + rel)
            if p is not None:
                return p
        return None


def _along(room: Room, p: Placed) -> float:
    """Position of a wall-placed object along its wall (inverse of ``wall_point``)."""
    w = p.wall or 0
    return {0: p.y, 1: -p.y, 2: -p.x, 3: p.x}[w]


def spread(k: int, n: int) -> float:
    """Fraction along a surface for the k-th of n side-by-side objects (edges first)."""
    return 0.5 if n == 1 else k / (n - 1)


def central_keepout(room: Room, half: float = 0.4) -> tuple[np.ndarray, np.ndarray]:
    """The start area around the room centre, kept free for the robot."""
    return np.array([-half, -half, 0.0]), np.array([half, half, room.height])


def _common(f: Furnisher, pictures: tuple[int, int], clock: float, plants: tuple[int, int],
            trash: float) -> None:
    f.wall_art(f.n(*pictures), f.chance(clock))
    for _ in range(f.n(*plants)):
        f.against_wall(f.make("plant", floor=True), gap=0.05) or f.free(f.make("plant", floor=True))
    if f.chance(trash):
        f.against_wall(f.make("trash can"), gap=0.05)


def bedroom(f: Furnisher) -> None:
    bed = None
    for double in (True, False) if f.chance(0.6) else (False,):
        shape = f.make("bed", double=double)
        bed = f.against_wall(shape, corner=0.55) or f.against_wall(shape, corner=0.05)
        if bed is not None:
            break
    if bed is not None:
        for side in (-1, 1):
            if not f.chance(0.8):
                continue
            ns = f.make("nightstand")
            t = _along(f.room, bed) + side * (bed.shape.size[1] / 2 + ns.size[1] / 2 + 0.05)
            stand = f.against_wall(ns, walls=[bed.wall or 0], t=t)
            if stand is not None:
                if f.chance(0.8) and f.layout.count("lamp") == 0:  # one bedside lamp
                    f.on(f.make("lamp"), stand)
                f.scatter(("book", "cup", "bottle"), [stand], f.n(0, 2))
                if f.chance(0.4):  # a reading light on the wall over the nightstand
                    f.hang_above(f.make("light"), stand, (0.45, 0.7))
        if f.chance(0.7):
            f.picture_above(bed)
        if f.chance(0.6):  # a folded blanket at the foot end (+x) of the bed
            f.on(f.make("blanket"), bed, yaw_rel=0.0, uv=(0.97, 0.5)) or f.on(f.make("blanket"), bed)
        for cat, p_ in (("teddy bear", 0.35), ("bag", 0.25)):
            if f.chance(p_):
                f.on(f.make(cat), bed)
        n_p = max(1, int(bed.shape.size[1] / 0.7))
        for k in range(n_p):
            f.on(f.make("pillow"), bed, yaw_rel=0.0, uv=(0.02, spread(k, n_p)))
    wd = f.against_wall(f.make("wardrobe"), corner=0.1)
    if wd is not None and f.chance(0.5):
        f.on(f.make("suitcase" if f.chance(0.5) else "box"), wd)
    f.windows(1 if f.chance(0.65) else 2)
    if f.chance(0.6):
        dsk = f.against_wall(f.make("desk"))
        if dsk is not None:
            f.in_front(f.make("chair"), dsk, 0.02)
            f.scatter(SMALL["bedroom"], [dsk], f.n(1, 4))
            if f.chance(0.5):
                f.on(f.make("laptop"), dsk, yaw_rel=0.0)
            if f.chance(0.5):
                f.scatter(("book", "box", "plant"), [f.hang_above(f.make("wall rack"), dsk, (0.45, 0.7))], f.n(0, 2))
    if f.chance(0.6):
        sh = f.against_wall(f.make("shelf"))
        f.group_on("book", sh, f.n(2, 5))
    if f.chance(0.5):
        f.free(f.make("rug"), yaw=float(f.rng.choice([0.0, np.pi / 2])))
    if f.chance(0.4):
        f.against_wall(f.make("mirror"), z=float(f.rng.uniform(1.0, 1.3)), mount="wall", gap=0.0, tries=20)
    if f.chance(0.4):  # a chest of drawers with a small tv, a lamp or a plant on it
        cab = f.against_wall(f.make("cabinet"))
        if cab is not None:
            f.on(f.make(("tv", "lamp", "plant")[int(f.rng.integers(3))]), cab, yaw_rel=0.0)
    for _ in range(f.n(0, 2)):
        f.against_wall(f.make("box", small=False), gap=0.05)
    if f.chance(0.6):  # over the bed when there is one
        f.ceiling_light(*((bed.x, bed.y) if bed is not None else (0.0, 0.0)))
    _common(f, (0, 2), 0.4, (0, 1), 0.5)


def living_room(f: Furnisher) -> None:
    sofa = f.against_wall(f.make("sofa"), corner=0.3)
    if sofa is not None:
        ct = f.in_front(f.make("coffee table"), sofa, 0.4, facing=False)
        n = f.n(2, 4)
        for k in range(n):
            pil = f.make("pillow", small=True)
            f.on(pil, sofa, yaw_rel=0.0, uv=(0.05, spread(k, n))) or f.on(pil, sofa)
        if f.chance(0.35):
            f.on(f.make("blanket"), sofa)
        if f.chance(0.7):
            f.picture_above(sofa)
        if ct is not None:
            f.scatter(SMALL["living room"], [ct], f.n(2, 4))
            if f.chance(0.3):
                f.on(f.make("laptop"), ct)
            if f.chance(0.6):
                f.ceiling_light(ct.x, ct.y)
    f.windows(1 if f.chance(0.65) else 2)
    for _ in range(f.n(1, 2)):
        arm = f.against_wall(f.make("armchair"), corner=0.2) or f.free(f.make("armchair"))
        if arm is not None and f.chance(0.35):
            f.hang_above(f.make("light"), arm, (0.5, 0.8))
    tvs = f.against_wall(f.make("tv stand"))
    if tvs is not None:
        f.on(f.make("tv"), tvs, yaw_rel=0.0, uv=(0.3, 0.5))
        if f.chance(0.4):
            f.scatter(("vase", "plant", "box"), [f.hang_above(f.make("wall rack"), tvs, (1.0, 1.2))], f.n(0, 2))
    if f.chance(0.6):
        fp = f.against_wall(f.make("fireplace"))
        if fp is not None:
            f.scatter(("vase", "candle", "bowl", "plant"), [fp], f.n(1, 3))
            if f.chance(0.5):
                f.hang_above(f.make("clock" if f.chance(0.5) else "mirror"), fp, (0.25, 0.5))
    sh = f.against_wall(f.make("shelf"))
    f.group_on("book", sh, f.n(2, 6))
    f.scatter(("vase", "box", "plant"), [s for s in [sh] if s is not None], f.n(0, 2))
    if f.chance(0.5):
        cab = f.against_wall(f.make("cabinet"))
        f.scatter(("vase", "bowl", "lamp"), [c for c in [cab] if c is not None], f.n(1, 2))
    if f.chance(0.7):
        f.against_wall(f.make("lamp", floor=True), gap=0.1) or f.free(f.make("lamp", floor=True))
    if f.chance(0.6):
        f.free(f.make("rug"), yaw=float(f.rng.choice([0.0, np.pi / 2])))
    _common(f, (0, 2), 0.6, (1, 2), 0.3)


def office(f: Furnisher) -> None:
    desks = []
    for _ in range(f.n(1, 3)):
        d = f.against_wall(f.make("desk"), corner=0.1)
        if d is None:
            continue
        desks.append(d)
        f.on(f.make("monitor"), d, yaw_rel=0.0, uv=(0.05, float(f.rng.uniform(0.3, 0.7))))
        if f.chance(0.8):
            f.on(f.make("keyboard"), d, yaw_rel=0.0, uv=(0.7, float(f.rng.uniform(0.3, 0.7))))
        f.in_front(f.make("chair"), d, 0.02)
        f.scatter(SMALL["office"], [d], f.n(1, 3))
        if f.chance(0.5):
            f.scatter(("book", "box"), [f.hang_above(f.make("wall rack"), d, (0.55, 0.75))], f.n(0, 2))
        elif f.chance(0.4):
            f.hang_above(f.make("light"), d, (0.5, 0.8))
    if desks and f.chance(0.7) and not any(o.category == "laptop" for o in f.layout.objects.values()):
        f.on(f.make("laptop"), desks[int(f.rng.integers(len(desks)))], yaw_rel=0.0)
    f.windows(1 if f.chance(0.65) else 2)
    for _ in range(f.n(1, 2)):
        sh = f.against_wall(f.make("shelf"))
        if sh is not None:
            f.group_on("book", sh, f.n(1, 3))
            f.scatter(("box", "plant"), [sh], f.n(0, 2))
    for _ in range(f.n(0, 2)):
        cab = f.against_wall(f.make("cabinet"))
        if cab is not None:
            f.scatter(("plant", "box", "cup", "bottle"), [cab], f.n(0, 2))
    for _ in range(f.n(0, 2)):
        f.free(f.make("box", small=False))
    if f.chance(0.5):  # over a desk when there is one
        d = desks[int(f.rng.integers(len(desks)))] if desks else None
        f.ceiling_light(*((d.x, d.y) if d is not None else (0.0, 0.0)))
    _common(f, (0, 1), 0.7, (1, 2), 0.9)


def kitchen(f: Furnisher) -> None:
    counters = []
    for _ in range(f.n(1, 2)):
        c = f.against_wall(f.make("counter"), corner=0.0, gap=0.0)
        if c is not None:
            counters.append(c)
            if f.chance(0.8):  # upper cabinets over the counter
                kc = f.make("kitchen cabinet", width=float(c.shape.size[1]) * float(f.rng.uniform(0.6, 1.0)))
                f.against_wall(kc, walls=[c.wall or 0], t=_along(f.room, c), z=1.45, mount="wall", gap=0.0)
            if f.chance(0.6) and f.layout.count("microwave") == 0:
                f.on(f.make("microwave"), c, yaw_rel=0.0, uv=(0.1, float(f.rng.uniform())))
    f.against_wall(f.make("refrigerator"), corner=0.0)
    f.against_wall(f.make("oven"), corner=0.2)
    f.windows(1 if f.chance(0.65) else 2)
    for cat, p_ in (("kettle", 0.6), ("coffee maker", 0.5)):
        if counters and f.chance(p_):
            f.on(f.make(cat), counters[int(f.rng.integers(len(counters)))])
    f.scatter(SMALL["kitchen"], counters, f.n(3, 6))
    shape = f.make("table", size=(f.rng.uniform(0.75, 0.9), f.rng.uniform(1.0, 1.4), 0.75))
    tb = f.free(shape, yaw=float(f.rng.choice([0.0, np.pi / 2]))) or f.against_wall(shape)
    if tb is not None:
        if f.chance(0.7):
            f.ceiling_light(tb.x, tb.y)
        f.chairs_around(tb, f.n(2, 4))
        f.scatter(("cup", "bowl", "vase", "bottle"), [tb], f.n(2, 4))
        if f.chance(0.25):
            f.on(f.make("laptop"), tb)
    stools = [f.against_wall(f.make("stool"), gap=0.05) or f.free(f.make("stool")) for _ in range(f.n(0, 2))]
    if f.chance(0.4):
        f.scatter(("bag",), stools, 1)
    if f.chance(0.4):
        cab = f.against_wall(f.make("cabinet"))
        f.scatter(("bowl", "plant", "bottle"), [c for c in [cab] if c is not None], f.n(1, 2))
    _common(f, (0, 1), 0.7, (0, 1), 0.9)


def dining_room(f: Furnisher) -> None:
    tb = f.free(f.make("table", size=(f.rng.uniform(0.85, 1.0), f.rng.uniform(1.4, 1.9), 0.75)),
                yaw=float(f.rng.choice([0.0, np.pi / 2])), margin=1.0)
    if tb is not None:
        if f.chance(0.8):
            f.ceiling_light(tb.x, tb.y)
        f.chairs_around(tb, f.n(4, 6))
        f.scatter(SMALL["dining room"], [tb], f.n(2, 4))
        if f.chance(0.5):
            f.on(f.make("candle"), tb)
    f.windows(1 if f.chance(0.65) else 2)
    for _ in range(f.n(1, 2)):
        cab = f.against_wall(f.make("cabinet"))
        if cab is not None:
            f.scatter(("vase", "bowl", "bottle", "lamp"), [cab], f.n(1, 3))
            if f.chance(0.4):
                f.hang_above(f.make("mirror" if f.chance(0.5) else "light"), cab, (0.3, 0.6))
    if f.chance(0.6):
        sh = f.against_wall(f.make("shelf"))
        f.group_on("book", sh, f.n(1, 4))
        f.scatter(("vase", "bowl", "box"), [s for s in [sh] if s is not None], f.n(0, 2))
    if f.chance(0.5):
        f.against_wall(f.make("armchair"))
    if f.chance(0.5):
        f.against_wall(f.make("lamp", floor=True), gap=0.1)
    _common(f, (0, 2), 0.6, (1, 2), 0.3)


RECIPES: dict[str, Callable[[Furnisher], None]] = {
    "bedroom": bedroom, "living room": living_room, "office": office, "kitchen": kitchen,
    "dining room": dining_room,
}


def furnish(kind: str, rng: np.random.Generator, first_id: int, detail: int = 1) -> tuple[Layout, int]:
    """A furnished room of ``kind``; returns the layout and the next free object id."""
    if kind not in RECIPES:
        raise ValueError(f"unknown room kind {kind!r}; expected one of {sorted(RECIPES)}")
    (w0, w1), (d0, d1) = ROOM_SIZES[kind]
    room = Room(kind, round(float(rng.uniform(w0, w1)), 2), round(float(rng.uniform(d0, d1)), 2),
                round(float(rng.uniform(2.5, 2.8)), 2))
    layout = Layout(room, keepouts=[central_keepout(room)])
    f = Furnisher(layout, rng, first_id, detail)
    f.door()
    RECIPES[kind](f)
    return layout, f.next_id
