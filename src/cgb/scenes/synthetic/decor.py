"""Decor of synthetic rooms: things that rest on furniture or hang above it.

Blankets, toys, bags and suitcases on beds, sofas and wardrobes; kettles and
coffee makers on counters; candles on mantels and tables; wall lights,
mirrors and wall racks (shallow wall shelves) hanging above furniture. They
give the benchmark its vertical and support relations ("the blanket on the
bed", "the table below the wall rack", "the bed with a teddy bear on top of
it"). Labels are official 3RScan labels; same local-frame convention as
``cgb.scenes.synthetic.furniture`` (front = +x, back of wall items at -x).
"""

from __future__ import annotations

import numpy as np

from cgb.scenes.synthetic.furniture import FABRIC, METAL, WHITE, WOOD, _mb, pick
from cgb.scenes.synthetic.shapes import Shape

WARM = [(240, 230, 200), (230, 225, 215), (210, 190, 160)]
PLUSH = [(160, 120, 80), (200, 170, 120), (230, 220, 210), (120, 90, 70)]


def blanket(rng: np.random.Generator, detail: int = 1) -> Shape:
    """A folded blanket: two stacked soft slabs."""
    sx, sy, h = rng.uniform(0.32, 0.45), rng.uniform(0.7, 1.1), rng.uniform(0.05, 0.09)
    col = pick(rng, FABRIC + WHITE)
    b = _mb(detail)
    b.box((-sx / 2, -sy / 2, 0), (sx / 2, sy / 2, h * 0.55), col)
    b.box((-sx / 2 + 0.01, -sy / 2 + 0.02, h * 0.55), (sx / 2 - 0.02, sy / 2 - 0.01, h), col * 0.92)
    return b.build("blanket")


def teddy_bear(rng: np.random.Generator, detail: int = 1) -> Shape:
    """A sitting teddy bear: body, head and two ears."""
    s = rng.uniform(0.8, 1.2)
    col = pick(rng, PLUSH)
    b = _mb(detail)
    seg = 10 * max(1, detail)
    b.blob((0, 0, 0.08 * s), (0.08 * s, 0.09 * s, 0.08 * s), col, segments=seg)
    b.blob((0.01 * s, 0, 0.2 * s), (0.06 * s, 0.065 * s, 0.06 * s), col * 1.05, segments=seg)
    for side in (-1, 1):
        b.blob((0.0, side * 0.045 * s, 0.255 * s), (0.02 * s, 0.02 * s, 0.02 * s), col * 0.9, segments=8)
    return b.build("teddy bear")


def bag(rng: np.random.Generator, detail: int = 1) -> Shape:
    """A tote bag with two handles."""
    sx, sy, h = rng.uniform(0.12, 0.18), rng.uniform(0.3, 0.42), rng.uniform(0.25, 0.33)
    col = pick(rng, FABRIC + [(90, 60, 40)])
    b = _mb(detail)
    b.box((-sx / 2, -sy / 2, 0), (sx / 2, sy / 2, h), col)
    for y in (-sy / 4, sy / 4):
        b.box((-0.01, y - 0.01, h), (0.01, y + 0.01, h + 0.08), col * 0.7)
    return b.build("bag")


def suitcase(rng: np.random.Generator, detail: int = 1) -> Shape:
    """A hard suitcase lying flat (handle on top)."""
    sx, sy, h = rng.uniform(0.4, 0.48), rng.uniform(0.55, 0.7), rng.uniform(0.2, 0.26)
    col = pick(rng, [(40, 60, 110), (150, 40, 40), (60, 60, 65), (180, 160, 120)])
    b = _mb(detail)
    b.box((-sx / 2, -sy / 2, 0), (sx / 2, sy / 2, h), col)
    b.box((-0.02, -0.08, h), (0.02, 0.08, h + 0.03), METAL[1])
    return b.build("suitcase")


def kettle(rng: np.random.Generator, detail: int = 1) -> Shape:
    """An electric kettle: tapered body, lid, handle at -x and a spout at +x."""
    r, h = rng.uniform(0.07, 0.09), rng.uniform(0.2, 0.25)
    col = pick(rng, METAL + WHITE + [(40, 40, 45)])
    b = _mb(detail)
    b.frustum(0, 0, 0, h, r, r * 0.8, col, top_color=col * 0.8)
    b.box((-r - 0.03, -0.012, h * 0.2), (-r + 0.005, 0.012, h * 0.85), col * 0.6)
    b.box((r * 0.8, -0.012, h * 0.6), (r + 0.035, 0.012, h * 0.72), col * 0.9)
    return b.build("kettle")


def coffee_maker(rng: np.random.Generator, detail: int = 1) -> Shape:
    """A drip coffee maker: a tower with a water tank and a glass pot in front."""
    sx, sy, h = rng.uniform(0.2, 0.26), rng.uniform(0.18, 0.22), rng.uniform(0.3, 0.38)
    col = pick(rng, [(30, 30, 32), (200, 200, 205), (170, 40, 40)])
    b = _mb(detail)
    b.box((-sx / 2, -sy / 2, 0), (sx / 2, sy / 2, 0.04), col)
    b.box((-sx / 2, -sy / 2, 0.04), (-sx / 2 + 0.09, sy / 2, h), col)
    b.box((-sx / 2, -sy / 2, h - 0.06), (sx / 2, sy / 2, h), col * 0.9)
    b.frustum(0.03, 0, 0.04, 0.16, 0.06, 0.05, (120, 90, 60), top_color=(60, 40, 25))
    return b.build("coffee maker")


def candle(rng: np.random.Generator, detail: int = 1) -> Shape:
    """A pillar candle on a small holder."""
    r, h = rng.uniform(0.025, 0.04), rng.uniform(0.08, 0.2)
    b = _mb(detail)
    b.frustum(0, 0, 0, 0.015, r * 1.6, r * 1.5, pick(rng, METAL + WOOD[:2]))
    b.frustum(0, 0, 0.015, h, r, r, pick(rng, WARM + [(160, 40, 40)]), top_color=(240, 230, 200))
    b.box((-0.002, -0.002, h), (0.002, 0.002, h + 0.015), (30, 30, 30))
    return b.build("candle")


def mirror(rng: np.random.Generator, detail: int = 1) -> Shape:
    """A framed wall mirror; the glass faces +x."""
    w, h = rng.uniform(0.4, 0.7), rng.uniform(0.5, 0.9)
    frame = pick(rng, WOOD + METAL + [(30, 30, 30)])
    b = _mb(detail)
    b.box((-0.015, -w / 2, 0), (0.015, w / 2, h), frame)
    b.box((0.015, -w / 2 + 0.03, 0.03), (0.02, w / 2 - 0.03, h - 0.03), (205, 215, 220))
    return b.build("mirror")


def wall_light(rng: np.random.Generator, detail: int = 1) -> Shape:
    """A wall light (sconce): a back plate and a shade held off the wall by an arm."""
    r = rng.uniform(0.07, 0.1)
    metal, shade = pick(rng, METAL + [(180, 150, 90)]), pick(rng, WARM)
    b = _mb(detail)
    b.box((-0.01, -0.04, 0.05), (0.01, 0.04, 0.17), metal)
    b.box((0.01, -0.01, 0.1), (0.12, 0.01, 0.12), metal)
    b.frustum(0.12 + r * 0.2, 0, 0.04, 0.2, r, r * 0.7, shade, top_color=shade * 0.8)
    return b.build("light")


def wall_rack(rng: np.random.Generator, detail: int = 1) -> Shape:
    """A shallow wall shelf of one or two boards on brackets (each board a surface)."""
    sx, sy = rng.uniform(0.2, 0.26), rng.uniform(0.6, 1.0)
    n = int(rng.integers(1, 3))
    gap = rng.uniform(0.28, 0.34)
    col, t, base = pick(rng, WOOD + WHITE), 0.025, 0.12
    b = _mb(detail)
    for k in range(n):
        z0 = base + k * gap
        for y in (-sy / 2 + 0.08, sy / 2 - 0.1):  # brackets under the board, against the wall
            b.box((-sx / 2, y, z0 - (base if k == 0 else 0.05)), (-sx / 2 + 0.02, y + 0.02, z0), METAL[1])
        b.box((-sx / 2, -sy / 2, z0), (sx / 2, sy / 2, z0 + t), col)
        b.surface(-sx / 2 + 0.01, sx / 2 - 0.01, -sy / 2 + 0.01, sy / 2 - 0.01, z0 + t,
                  gap - t - 0.01 if k < n - 1 else 0.45)
    return b.build("wall rack")


BUILDERS = {
    "blanket": blanket, "teddy bear": teddy_bear, "bag": bag, "suitcase": suitcase, "kettle": kettle,
    "coffee maker": coffee_maker, "candle": candle, "mirror": mirror, "light": wall_light,
    "wall rack": wall_rack,
}
