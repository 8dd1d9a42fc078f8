"""Parametric furniture: floor-standing objects of synthetic rooms.

Every builder takes a random generator and a detail level and returns a
``Shape`` in its local frame (front = +x, footprint centred, bottom at z = 0)
with realistic sizes (metres) and colours drawn from small palettes. Surfaces
that carry other objects (table tops, shelf boards, mattresses, seats) are
declared on the shape.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from cgb.scenes.synthetic.shapes import MeshBuilder, Shape

WOOD = [(150, 105, 65), (120, 80, 50), (185, 145, 100), (95, 65, 45), (200, 170, 130)]
PAINT = [(235, 235, 230), (200, 200, 195), (60, 60, 65), (170, 60, 50), (70, 100, 140), (110, 130, 95)]
FABRIC = [(90, 100, 120), (150, 60, 60), (70, 110, 90), (180, 170, 150), (60, 60, 70), (200, 140, 80)]
METAL = [(150, 150, 155), (90, 90, 95), (200, 200, 205)]
WHITE = [(240, 240, 238), (225, 228, 230)]
DARK = (25, 25, 30)


def pick(rng: np.random.Generator, palette: Sequence[Sequence[float]], jitter: float = 0.08) -> np.ndarray:
    """A palette colour with its brightness jittered by up to ``jitter``."""
    c = np.asarray(palette[int(rng.integers(len(palette)))], dtype=np.float64)
    return np.clip(c * (1 + rng.uniform(-jitter, jitter)), 0, 255)


def _mb(detail: int) -> MeshBuilder:
    return MeshBuilder(segments=16 * max(1, detail))


def _legs(b: MeshBuilder, sx: float, sy: float, h: float, t: float, color: np.ndarray, inset: float = 0.02) -> None:
    for ix in (-1, 1):
        for iy in (-1, 1):
            x, y = ix * (sx / 2 - inset - t / 2), iy * (sy / 2 - inset - t / 2)
            b.box((x - t / 2, y - t / 2, 0), (x + t / 2, y + t / 2, h), color)


def table(rng: np.random.Generator, detail: int = 1, *, size: Sequence[float] | None = None,
          category: str = "table") -> Shape:
    """Four-legged table; ``size`` = (depth x, width y, height)."""
    sx, sy, h = size or (rng.uniform(0.8, 1.0), rng.uniform(1.2, 1.8), rng.uniform(0.73, 0.77))
    wood = pick(rng, WOOD)
    b, top = _mb(detail), 0.04
    b.box((-sx / 2, -sy / 2, h - top), (sx / 2, sy / 2, h), wood)
    _legs(b, sx, sy, h - top, 0.05, wood * 0.85, inset=0.04)
    b.surface(-sx / 2 + 0.03, sx / 2 - 0.03, -sy / 2 + 0.03, sy / 2 - 0.03, h)
    return b.build(category)


def coffee_table(rng: np.random.Generator, detail: int = 1) -> Shape:
    """Low table with a lower shelf."""
    sx, sy, h = rng.uniform(0.5, 0.65), rng.uniform(0.9, 1.2), rng.uniform(0.38, 0.45)
    wood = pick(rng, WOOD)
    b = _mb(detail)
    b.box((-sx / 2, -sy / 2, h - 0.035), (sx / 2, sy / 2, h), wood)
    b.box((-sx / 2 + 0.05, -sy / 2 + 0.05, 0.1), (sx / 2 - 0.05, sy / 2 - 0.05, 0.12), wood * 0.9)
    _legs(b, sx, sy, h - 0.035, 0.045, wood * 0.8)
    b.surface(-sx / 2 + 0.03, sx / 2 - 0.03, -sy / 2 + 0.03, sy / 2 - 0.03, h)
    return b.build("coffee table")


def desk(rng: np.random.Generator, detail: int = 1) -> Shape:
    """Desk with a drawer pedestal on one side and a leg panel on the other."""
    sx, sy, h = rng.uniform(0.6, 0.75), rng.uniform(1.2, 1.6), rng.uniform(0.73, 0.76)
    col = pick(rng, WOOD + WHITE)
    b = _mb(detail)
    b.box((-sx / 2, -sy / 2, h - 0.03), (sx / 2, sy / 2, h), col)
    b.box((-sx / 2 + 0.02, -sy / 2 + 0.02, 0), (sx / 2 - 0.02, -sy / 2 + 0.42, h - 0.03), col * 0.9)
    for k in range(3):  # drawer fronts
        z0 = 0.05 + k * (h - 0.1) / 3
        b.box((sx / 2 - 0.02, -sy / 2 + 0.05, z0), (sx / 2 - 0.005, -sy / 2 + 0.39, z0 + (h - 0.1) / 3 - 0.02),
              col * 1.05)
    b.box((-sx / 2 + 0.02, sy / 2 - 0.05, 0), (sx / 2 - 0.02, sy / 2 - 0.02, h - 0.03), col * 0.9)
    b.box((-sx / 2 + 0.02, -sy / 2 + 0.42, h - 0.4), (-sx / 2 + 0.04, sy / 2 - 0.05, h - 0.03), col * 0.8)
    b.surface(-sx / 2 + 0.03, sx / 2 - 0.03, -sy / 2 + 0.03, sy / 2 - 0.03, h)
    return b.build("desk")


def chair(rng: np.random.Generator, detail: int = 1) -> Shape:
    """Chair: four legs, a seat and a back at -x."""
    s, hs, hb = rng.uniform(0.42, 0.48), rng.uniform(0.44, 0.47), rng.uniform(0.85, 0.95)
    wood, seat = pick(rng, WOOD + METAL), pick(rng, FABRIC + WOOD)
    b = _mb(detail)
    b.box((-s / 2, -s / 2, hs - 0.05), (s / 2, s / 2, hs), seat)
    _legs(b, s, s, hs - 0.05, 0.035, wood, inset=0.01)
    for y in (-s / 2 + 0.01, s / 2 - 0.045):  # back posts
        b.box((-s / 2 + 0.01, y, hs), (-s / 2 + 0.045, y + 0.035, hb), wood)
    b.box((-s / 2 + 0.005, -s / 2 + 0.01, hb - 0.22), (-s / 2 + 0.05, s / 2 - 0.01, hb), seat * 0.95)
    b.surface(-s / 2 + 0.06, s / 2 - 0.02, -s / 2 + 0.02, s / 2 - 0.02, hs, 0.4)
    return b.build("chair")


def stool(rng: np.random.Generator, detail: int = 1) -> Shape:
    """Round stool on three splayed-looking legs."""
    r, h = rng.uniform(0.16, 0.2), rng.choice([rng.uniform(0.44, 0.5), rng.uniform(0.62, 0.72)])
    col, seat = pick(rng, WOOD + METAL), pick(rng, WOOD + FABRIC)
    b = _mb(detail)
    b.frustum(0, 0, h - 0.04, h, r, r, seat)
    for k in range(3):
        a = 2 * np.pi * k / 3
        b.frustum(0.7 * r * np.cos(a), 0.7 * r * np.sin(a), 0, h - 0.04, 0.02, 0.018, col,
                  segments=6 * max(1, detail))
    b.frustum(0, 0, 0.2 * h, 0.2 * h + 0.02, 0.75 * r, 0.75 * r, col, segments=6 * max(1, detail))
    return b.build("stool")


def bed(rng: np.random.Generator, detail: int = 1, *, double: bool | None = None) -> Shape:
    """Bed: frame, mattress, blanket and a headboard at -x (pillows are separate objects)."""
    double = bool(rng.uniform() < 0.6) if double is None else double
    sx, sy = rng.uniform(2.0, 2.15), rng.uniform(1.4, 1.65) if double else rng.uniform(0.9, 1.0)
    frame, top = pick(rng, WOOD + PAINT[:3]), rng.uniform(0.5, 0.58)
    # A tall headboard, or (half the beds) a low one just over the mattress (then the bed's box top is its top).
    hb_h = rng.uniform(0.9, 1.1) if rng.uniform() < 0.5 else top + rng.uniform(0.02, 0.08)
    b = _mb(detail)
    b.box((-sx / 2 + 0.06, -sy / 2, 0.08), (sx / 2, sy / 2, 0.32), frame)
    _legs(b, sx - 0.06, sy, 0.08, 0.06, frame * 0.8)
    b.transform_since(b.mark() - 4, np.eye(3), offset=(0.03, 0, 0))
    b.box((-sx / 2 + 0.08, -sy / 2 + 0.02, 0.32), (sx / 2 - 0.02, sy / 2 - 0.02, top - 0.03), WHITE[0])
    blanket = pick(rng, FABRIC)
    b.box((-sx / 2 + 0.7, -sy / 2 + 0.01, top - 0.03), (sx / 2 - 0.01, sy / 2 - 0.01, top), blanket)
    b.box((-sx / 2 + 0.08, -sy / 2 + 0.02, top - 0.03), (-sx / 2 + 0.7, sy / 2 - 0.02, top), WHITE[1])
    b.box((-sx / 2, -sy / 2, 0), (-sx / 2 + 0.06, sy / 2, hb_h), frame * 0.9)
    b.surface(-sx / 2 + 0.1, sx / 2 - 0.05, -sy / 2 + 0.05, sy / 2 - 0.05, top, 0.6)
    return b.build("bed")


def _upholstered(rng: np.random.Generator, detail: int, sy: float, category: str, n_cushions: int) -> Shape:
    sx, h, seat_h = rng.uniform(0.82, 0.95), rng.uniform(0.78, 0.9), rng.uniform(0.42, 0.46)
    fab = pick(rng, FABRIC)
    arm, back = 0.16, 0.2
    b = _mb(detail)
    b.box((-sx / 2, -sy / 2, 0.06), (sx / 2, sy / 2, seat_h - 0.12), fab * 0.9)
    _legs(b, sx, sy, 0.06, 0.05, pick(rng, WOOD) * 0.7)
    b.box((-sx / 2, -sy / 2 + arm, seat_h - 0.12), (-sx / 2 + back, sy / 2 - arm, h), fab * 0.95)
    for y0 in (-sy / 2, sy / 2 - arm):
        b.box((-sx / 2, y0, seat_h - 0.12), (sx / 2, y0 + arm, seat_h + 0.16), fab)
    w = (sy - 2 * arm) / n_cushions
    for k in range(n_cushions):
        y0 = -sy / 2 + arm + k * w
        b.box((-sx / 2 + back, y0 + 0.005, seat_h - 0.12), (sx / 2 - 0.01, y0 + w - 0.005, seat_h), fab * 1.05)
    b.surface(-sx / 2 + back + 0.02, sx / 2 - 0.05, -sy / 2 + arm + 0.02, sy / 2 - arm - 0.02, seat_h, 0.5)
    return b.build(category)


def sofa(rng: np.random.Generator, detail: int = 1) -> Shape:
    """Sofa with a back at -x, two arms and seat cushions."""
    n = int(rng.integers(2, 4))
    return _upholstered(rng, detail, rng.uniform(0.6, 0.7) * n + 0.32, "sofa", n)


def armchair(rng: np.random.Generator, detail: int = 1) -> Shape:
    """One-seat upholstered chair."""
    return _upholstered(rng, detail, rng.uniform(0.8, 0.92), "armchair", 1)


def shelf(rng: np.random.Generator, detail: int = 1) -> Shape:
    """Open bookshelf: sides, back and evenly spaced boards (each a surface)."""
    sx, sy, h = rng.uniform(0.3, 0.36), rng.uniform(0.8, 1.2), rng.uniform(1.4, 2.0)
    col, t = pick(rng, WOOD + WHITE), 0.02
    n = int(np.clip(round(h / 0.38), 3, 5))
    b = _mb(detail)
    for y0 in (-sy / 2, sy / 2 - t):
        b.box((-sx / 2, y0, 0), (sx / 2, y0 + t, h), col)
    b.box((-sx / 2, -sy / 2 + t, 0), (-sx / 2 + 0.01, sy / 2 - t, h), col * 0.8)
    gap = (h - 0.06 - t) / n
    for k in range(n + 1):
        z0 = 0.06 + k * gap
        b.box((-sx / 2 + 0.01, -sy / 2 + t, z0), (sx / 2, sy / 2 - t, z0 + t), col * 0.95)
        if k < n:
            b.surface(-sx / 2 + 0.02, sx / 2 - 0.01, -sy / 2 + t + 0.01, sy / 2 - t - 0.01, z0 + t, gap - t - 0.01)
    b.box((-sx / 2 + 0.01, -sy / 2 + t, 0), (sx / 2 - 0.01, sy / 2 - t, 0.06), col * 0.85)
    return b.build("shelf")


def _doors(b: MeshBuilder, x: float, y0: float, y1: float, z0: float, z1: float, n: int,
           col: np.ndarray, handle: np.ndarray) -> None:
    w = (y1 - y0) / n
    for k in range(n):
        a = y0 + k * w
        b.box((x, a + 0.004, z0), (x + 0.015, a + w - 0.004, z1), col)
        hy = a + w - 0.06 if k % 2 == 0 else a + 0.04
        zc = min(z1 - 0.08, (z0 + z1) / 2 + 0.3)
        b.box((x + 0.015, hy, zc - 0.08), (x + 0.035, hy + 0.02, zc + 0.08), handle)


def cabinet(rng: np.random.Generator, detail: int = 1) -> Shape:
    """Low cabinet with two doors."""
    sx, sy, h = rng.uniform(0.4, 0.5), rng.uniform(0.7, 1.2), rng.uniform(0.75, 0.95)
    col = pick(rng, WOOD + PAINT)
    b = _mb(detail)
    b.box((-sx / 2, -sy / 2, 0), (sx / 2 - 0.015, sy / 2, h - 0.02), col * 0.95)
    b.box((-sx / 2, -sy / 2 - 0.01, h - 0.02), (sx / 2 + 0.01, sy / 2 + 0.01, h), col)
    _doors(b, sx / 2 - 0.015, -sy / 2, sy / 2, 0.05, h - 0.04, 2, col * 1.05, np.array(METAL[0]))
    b.surface(-sx / 2 + 0.02, sx / 2 - 0.01, -sy / 2 + 0.02, sy / 2 - 0.02, h)
    return b.build("cabinet")


def nightstand(rng: np.random.Generator, detail: int = 1) -> Shape:
    """Small bedside cabinet with two drawers."""
    sx, sy, h = rng.uniform(0.38, 0.45), rng.uniform(0.4, 0.5), rng.uniform(0.5, 0.6)
    col = pick(rng, WOOD + WHITE)
    b = _mb(detail)
    b.box((-sx / 2, -sy / 2, 0), (sx / 2 - 0.015, sy / 2, h), col)
    for k in range(2):
        z0 = 0.06 + k * (h - 0.1) / 2
        b.box((sx / 2 - 0.015, -sy / 2 + 0.02, z0), (sx / 2, sy / 2 - 0.02, z0 + (h - 0.1) / 2 - 0.02), col * 1.08)
        b.box((sx / 2, -0.04, z0 + 0.1), (sx / 2 + 0.015, 0.04, z0 + 0.12), METAL[1])
    b.surface(-sx / 2 + 0.02, sx / 2 - 0.02, -sy / 2 + 0.02, sy / 2 - 0.02, h)
    return b.build("nightstand")


def tv_stand(rng: np.random.Generator, detail: int = 1) -> Shape:
    """Low wide stand with an open compartment."""
    sx, sy, h = rng.uniform(0.38, 0.45), rng.uniform(1.2, 1.6), rng.uniform(0.42, 0.52)
    col = pick(rng, WOOD + PAINT[2:3])
    b = _mb(detail)
    b.box((-sx / 2, -sy / 2, 0.05), (sx / 2, sy / 2, 0.08), col)
    b.box((-sx / 2, -sy / 2, h - 0.03), (sx / 2, sy / 2, h), col)
    for y0 in (-sy / 2, -0.01, sy / 2 - 0.02):
        b.box((-sx / 2, y0, 0.08), (sx / 2, y0 + 0.02, h - 0.03), col * 0.9)
    b.box((-sx / 2, -sy / 2, 0.08), (-sx / 2 + 0.01, sy / 2, h - 0.03), col * 0.7)
    _legs(b, sx, sy, 0.05, 0.04, col * 0.6)
    b.surface(-sx / 2 + 0.02, sx / 2 - 0.02, -sy / 2 + 0.02, sy / 2 - 0.02, h)
    return b.build("tv stand")


def wardrobe(rng: np.random.Generator, detail: int = 1) -> Shape:
    """Tall wardrobe with two or three doors."""
    sx, sy, h = rng.uniform(0.55, 0.62), rng.uniform(1.0, 1.6), rng.uniform(1.9, 2.1)
    col = pick(rng, WOOD + WHITE)
    b = _mb(detail)
    b.box((-sx / 2, -sy / 2, 0), (sx / 2 - 0.015, sy / 2, h), col * 0.95)
    _doors(b, sx / 2 - 0.015, -sy / 2, sy / 2, 0.08, h - 0.03, 3 if sy > 1.3 else 2, col, np.array(METAL[0]))
    b.surface(-sx / 2 + 0.03, sx / 2 - 0.05, -sy / 2 + 0.03, sy / 2 - 0.03, h, 0.5)  # boxes on top
    return b.build("wardrobe")


def counter(rng: np.random.Generator, detail: int = 1) -> Shape:
    """Kitchen counter: base units with doors, a stone top and a sink basin."""
    sx, sy, h = 0.62, rng.uniform(1.6, 2.6), rng.uniform(0.88, 0.92)
    body, top = pick(rng, WHITE + PAINT[3:] + WOOD[:1]), pick(rng, [(60, 60, 62), (210, 205, 195), (120, 115, 105)])
    b = _mb(detail)
    b.box((-sx / 2, -sy / 2, 0.1), (sx / 2 - 0.04, sy / 2, h - 0.04), body * 0.95)
    b.box((-sx / 2, -sy / 2, 0), (sx / 2 - 0.09, sy / 2, 0.1), (40, 40, 42))
    _doors(b, sx / 2 - 0.04, -sy / 2, sy / 2, 0.12, h - 0.06, max(2, int(sy / 0.6)), body, np.array(METAL[0]))
    sink_y = float(rng.uniform(-sy / 2 + 0.5, sy / 2 - 0.5))
    ys = (-sy / 2, sink_y - 0.27, sink_y + 0.27, sy / 2)
    for y0, y1 in ((ys[0], ys[1]), (ys[2], ys[3])):
        b.box((-sx / 2, y0, h - 0.04), (sx / 2, y1, h), top)
        b.surface(-sx / 2 + 0.02, sx / 2 - 0.02, y0 + 0.02, y1 - 0.02, h)
    b.box((-sx / 2, ys[1], h - 0.04), (-sx / 2 + 0.08, ys[2], h), top)
    b.box((sx / 2 - 0.06, ys[1], h - 0.04), (sx / 2, ys[2], h), top)
    b.box((-sx / 2 + 0.08, ys[1], h - 0.2), (sx / 2 - 0.06, ys[2], h - 0.19), METAL[0])  # basin floor
    tap = rng.uniform(0.1, 0.13)  # a low mixer tap
    b.box((-sx / 2 + 0.02, sink_y - 0.015, h), (-sx / 2 + 0.05, sink_y + 0.015, h + tap), METAL[2])
    b.box((-sx / 2 + 0.02, sink_y - 0.015, h + tap - 0.03), (-sx / 2 + 0.2, sink_y + 0.015, h + tap), METAL[2])
    return b.build("counter")


def kitchen_cabinet(rng: np.random.Generator, detail: int = 1, *, width: float | None = None) -> Shape:
    """Wall-mounted upper kitchen cabinet with doors (hangs above a counter)."""
    sx, sy, h = rng.uniform(0.32, 0.36), width or rng.uniform(0.8, 1.6), rng.uniform(0.65, 0.75)
    col = pick(rng, WHITE + PAINT[3:] + WOOD[:1])
    b = _mb(detail)
    b.box((-sx / 2, -sy / 2, 0), (sx / 2 - 0.015, sy / 2, h), col * 0.95)
    _doors(b, sx / 2 - 0.015, -sy / 2, sy / 2, 0.01, h - 0.01, max(2, int(sy / 0.45)), col, np.array(METAL[0]))
    return b.build("kitchen cabinet")


def refrigerator(rng: np.random.Generator, detail: int = 1) -> Shape:
    """Tall fridge with freezer and fridge doors."""
    sx, sy, h = rng.uniform(0.62, 0.7), rng.uniform(0.6, 0.75), rng.uniform(1.75, 1.95)
    col = pick(rng, WHITE + METAL[:1] + [(40, 40, 45)], 0.03)
    b = _mb(detail)
    b.box((-sx / 2, -sy / 2, 0), (sx / 2 - 0.03, sy / 2, h), col * 0.95)
    split = h * 0.62
    for z0, z1 in ((0.02, split - 0.01), (split + 0.01, h - 0.01)):
        b.box((sx / 2 - 0.03, -sy / 2, z0), (sx / 2, sy / 2, z1), col)
        zc = z1 - 0.2 if z0 < split else z0 + 0.2
        b.box((sx / 2, sy / 2 - 0.06, zc - 0.15), (sx / 2 + 0.03, sy / 2 - 0.04, zc + 0.15), METAL[1])
    return b.build("refrigerator")


def oven(rng: np.random.Generator, detail: int = 1) -> Shape:
    """Free-standing cooker: oven door with a dark window, knobs and hob rings."""
    sx, sy, h = 0.6, rng.uniform(0.55, 0.62), rng.uniform(0.86, 0.9)
    col = pick(rng, WHITE + METAL[:1], 0.03)
    b = _mb(detail)
    b.box((-sx / 2, -sy / 2, 0), (sx / 2 - 0.02, sy / 2, h), col * 0.95)
    b.box((sx / 2 - 0.02, -sy / 2 + 0.02, 0.08), (sx / 2, sy / 2 - 0.02, h - 0.18), col, front=DARK)
    b.box((sx / 2 - 0.02, -sy / 2 + 0.02, h - 0.16), (sx / 2, sy / 2 - 0.02, h - 0.02), col * 0.85)
    for k in range(4):
        y = -sy / 2 + (k + 1) * sy / 5
        b.box((sx / 2, y - 0.015, h - 0.11), (sx / 2 + 0.02, y + 0.015, h - 0.07), DARK)
    for ix in (-1, 1):
        for iy in (-1, 1):
            b.frustum(ix * 0.13, iy * 0.13, h, h + 0.01, 0.08, 0.07, (45, 45, 48), segments=8 * max(1, detail))
    return b.build("oven")


def fireplace(rng: np.random.Generator, detail: int = 1) -> Shape:
    """Fireplace surround with a dark opening and a mantel shelf."""
    sx, sy, h = rng.uniform(0.35, 0.45), rng.uniform(1.2, 1.5), rng.uniform(1.0, 1.2)
    col = pick(rng, [(200, 190, 175), (160, 80, 60), (235, 230, 220), (120, 120, 125)])
    b = _mb(detail)
    ow, oh = sy * 0.5, h * 0.55
    b.box((-sx / 2, -sy / 2, 0), (sx / 2 - 0.06, -ow / 2, h - 0.06), col)
    b.box((-sx / 2, ow / 2, 0), (sx / 2 - 0.06, sy / 2, h - 0.06), col)
    b.box((-sx / 2, -ow / 2, oh), (sx / 2 - 0.06, ow / 2, h - 0.06), col * 0.95)
    b.box((-sx / 2, -ow / 2, 0), (-sx / 2 + 0.1, ow / 2, oh), (30, 25, 25))
    b.box((-sx / 2 + 0.1, -ow / 2, 0), (sx / 2 - 0.06, ow / 2, 0.03), (50, 45, 45))
    b.box((-sx / 2, -sy / 2 - 0.05, h - 0.06), (sx / 2, sy / 2 + 0.05, h), col * 1.05)
    b.surface(-sx / 2 + 0.02, sx / 2 - 0.02, -sy / 2 - 0.03, sy / 2 + 0.03, h, 0.8)
    return b.build("fireplace")


def radiator(rng: np.random.Generator, detail: int = 1) -> Shape:
    """Panel radiator of vertical fins on two feet."""
    sx, sy, h = 0.1, rng.uniform(0.6, 1.2), rng.uniform(0.5, 0.65)
    col = pick(rng, WHITE, 0.02)
    b = _mb(detail)
    n = int(sy / 0.06)
    for k in range(n):
        y0 = -sy / 2 + k * sy / n
        b.box((-sx / 2, y0 + 0.005, 0.1), (sx / 2, y0 + sy / n - 0.005, h), col)
    b.box((-sx / 2 + 0.02, -sy / 2, 0.14), (sx / 2 - 0.02, sy / 2, 0.17), col * 0.9)
    for y in (-sy / 2 + 0.05, sy / 2 - 0.08):
        b.box((-0.03, y, 0), (0.03, y + 0.03, 0.1), col * 0.8)
    return b.build("radiator")


BUILDERS = {
    "table": table, "coffee table": coffee_table, "desk": desk, "chair": chair, "stool": stool,
    "bed": bed, "sofa": sofa, "armchair": armchair, "shelf": shelf, "cabinet": cabinet,
    "nightstand": nightstand, "tv stand": tv_stand, "wardrobe": wardrobe, "counter": counter,
    "refrigerator": refrigerator, "kitchen cabinet": kitchen_cabinet, "oven": oven, "fireplace": fireplace, "radiator": radiator,
}
