"""Parametric small objects and wall fixtures of synthetic rooms.

Small objects (cups, books, lamps, monitors, ...) rest on the surfaces of
furniture or stand on the floor; wall fixtures (pictures, clocks, windows,
doors, curtains) hang on a wall with their back at local -x. Same local-frame
convention as ``cgb.scenes.synthetic.furniture``.
"""

from __future__ import annotations

import numpy as np

from cgb.scenes.synthetic.furniture import DARK, FABRIC, METAL, PAINT, WHITE, WOOD, _mb, pick
from cgb.scenes.synthetic.shapes import MeshBuilder, Shape, rot_axis

CERAMIC = [(235, 235, 230), (190, 60, 50), (60, 90, 150), (230, 200, 80), (90, 140, 110), (40, 40, 45)]
GLASS = [(70, 120, 70), (120, 80, 40), (150, 190, 200), (200, 200, 210)]
COVERS = [(160, 40, 40), (40, 70, 130), (40, 110, 70), (200, 170, 60), (90, 50, 110), (220, 220, 215)]
LEAF = [(60, 120, 50), (40, 95, 45), (85, 140, 60)]


def lamp(rng: np.random.Generator, detail: int = 1, *, floor: bool = False) -> Shape:
    """Lamp: base disc, stem and a conical shade; floor lamps are ~1.5 m tall."""
    h = rng.uniform(1.4, 1.7) if floor else rng.uniform(0.35, 0.55)
    rs = rng.uniform(0.18, 0.24) if floor else rng.uniform(0.1, 0.15)
    metal, shade = pick(rng, METAL + [(180, 150, 90)]), pick(rng, [(240, 230, 200), (225, 220, 210), (200, 180, 150)])
    b = _mb(detail)
    b.frustum(0, 0, 0, 0.03, rs * 0.8, rs * 0.7, metal)
    b.frustum(0, 0, 0.03, h - 0.2 * h / 1.2, 0.012, 0.012, metal, segments=8)
    b.frustum(0, 0, h - 0.28 * h / 1.2, h, rs, rs * 0.65, shade, top_color=shade * 0.8)
    return b.build("lamp")


def plant(rng: np.random.Generator, detail: int = 1, *, floor: bool = True) -> Shape:
    """Potted plant: a tapered pot, soil and two or three foliage blobs."""
    s = rng.uniform(0.8, 1.3) if floor else rng.uniform(0.22, 0.35)
    rp, hp = 0.16 * s if floor else 0.35 * s, 0.3 * s if floor else 0.35 * s
    b = _mb(detail)
    b.frustum(0, 0, 0, hp, rp * 0.75, rp, pick(rng, CERAMIC + [(170, 90, 60)]), top_color=(70, 50, 35))
    leaf = pick(rng, LEAF)
    fr = rp * (1.6 if floor else 1.3)
    for k in range(int(rng.integers(2, 4))):
        dx, dy = rng.uniform(-0.3, 0.3, size=2) * fr
        z = hp + fr * (0.9 + 0.8 * k) * (0.9 if floor else 0.6)
        b.blob((dx, dy, z), (fr, fr * rng.uniform(0.8, 1.1), fr * (1.0 if floor else 0.8)), leaf * (1 - 0.08 * k),
               segments=10 * max(1, detail))
    return b.build("plant")


def tv(rng: np.random.Generator, detail: int = 1) -> Shape:
    """Flat TV: a thin dark panel on a foot; the screen faces +x."""
    w = rng.uniform(0.95, 1.3)
    h = w * 0.58
    b = _mb(detail)
    b.box((-0.12, -0.2, 0), (0.12, 0.2, 0.02), (40, 40, 42))
    b.box((-0.03, -0.04, 0.02), (0.0, 0.04, 0.1), (40, 40, 42))
    b.box((-0.03, -w / 2, 0.1), (0.02, w / 2, 0.1 + h), (30, 30, 32), front=(12, 14, 20))
    return b.build("tv")


def monitor(rng: np.random.Generator, detail: int = 1) -> Shape:
    """Computer monitor: foot, neck and a screen facing +x."""
    w = rng.uniform(0.48, 0.62)
    h = w * 0.6
    col = pick(rng, [(35, 35, 38), (200, 200, 205)], 0.03)
    b = _mb(detail)
    b.box((-0.1, -0.11, 0), (0.08, 0.11, 0.015), col)
    b.box((-0.06, -0.025, 0.015), (-0.035, 0.025, 0.12), col)
    b.box((-0.035, -w / 2, 0.1), (0.0, w / 2, 0.1 + h), col, front=(15, 18, 25))
    return b.build("monitor")


def keyboard(rng: np.random.Generator, detail: int = 1) -> Shape:
    """Keyboard: a flat base with a lighter key field."""
    col = pick(rng, [(40, 40, 42), (225, 225, 225)], 0.03)
    b = _mb(detail)
    b.box((-0.07, -0.22, 0), (0.07, 0.22, 0.02), col)
    b.grid((-0.055, -0.205, 0.021), (0.11, 0, 0), (0, 0.41, 0), 4, 14, col * 0.8 + 30, jitter=0.05, rng=rng)
    return b.build("keyboard")


def laptop(rng: np.random.Generator, detail: int = 1) -> Shape:
    """Open laptop: base and a lid tilted back by ~105 degrees."""
    w, d = rng.uniform(0.32, 0.38), rng.uniform(0.22, 0.25)
    col = pick(rng, METAL + [(30, 30, 32)], 0.03)
    b = _mb(detail)
    b.box((-d / 2, -w / 2, 0), (d / 2, w / 2, 0.018), col)
    b.box((-d / 2 + 0.02, -w / 2 + 0.02, 0.018), (d / 2 - 0.06, w / 2 - 0.02, 0.02), col * 0.6)
    m = b.mark()
    b.box((-0.006, -w / 2, 0), (0.0, w / 2, d), col, front=(20, 25, 35))
    b.transform_since(m, rot_axis("y", -np.radians(15)), offset=(-d / 2 + 0.006, 0, 0.018))
    return b.build("laptop")


def book(rng: np.random.Generator, detail: int = 1, *, lying: bool = False) -> Shape:
    """Book: cover with lighter page block; upright (spine facing +x) or lying flat."""
    w, t, h = rng.uniform(0.14, 0.2), rng.uniform(0.02, 0.05), rng.uniform(0.2, 0.28)
    cover = pick(rng, COVERS)
    b = _mb(detail)
    b.box((-w / 2, -t / 2, 0), (w / 2, t / 2, h), cover, front=cover * 0.8)
    b.box((-w / 2 - 0.002, -t / 2 + 0.003, 0.004), (w / 2 - 0.005, t / 2 - 0.003, h - 0.004), (235, 230, 215))
    if lying:
        b.transform_since(0, rot_axis("x", np.pi / 2))
    return b.build("book")


def cup(rng: np.random.Generator, detail: int = 1) -> Shape:
    """Mug with a handle at +y."""
    r, h = rng.uniform(0.035, 0.045), rng.uniform(0.08, 0.105)
    col = pick(rng, CERAMIC)
    b = _mb(detail)
    b.frustum(0, 0, 0, h, r * 0.92, r, col, top_color=col * 0.5)
    b.box((-0.006, r - 0.002, h * 0.25), (0.006, r + 0.025, h * 0.35), col)
    b.box((-0.006, r + 0.015, h * 0.35), (0.006, r + 0.025, h * 0.7), col)
    b.box((-0.006, r - 0.002, h * 0.7), (0.006, r + 0.025, h * 0.8), col)
    return b.build("cup")


def bottle(rng: np.random.Generator, detail: int = 1) -> Shape:
    """Bottle: body, shoulder, neck and cap."""
    r, h = rng.uniform(0.03, 0.045), rng.uniform(0.24, 0.32)
    col = pick(rng, GLASS)
    b = _mb(detail)
    b.lathe(0, 0, [(r, 0), (r, h * 0.6), (r * 0.35, h * 0.78), (r * 0.32, h * 0.95)], col)
    b.frustum(0, 0, h * 0.95, h, r * 0.36, r * 0.36, pick(rng, PAINT + METAL))
    return b.build("bottle")


def vase(rng: np.random.Generator, detail: int = 1) -> Shape:
    """Vase: a lathed belly and flared neck."""
    r, h = rng.uniform(0.06, 0.1), rng.uniform(0.2, 0.38)
    col = pick(rng, CERAMIC + GLASS[2:])
    b = _mb(detail)
    b.lathe(0, 0, [(r * 0.6, 0), (r, h * 0.35), (r * 0.85, h * 0.6), (r * 0.45, h * 0.82), (r * 0.6, h)], col,
            top_color=col * 0.4)
    return b.build("vase")


def bowl(rng: np.random.Generator, detail: int = 1) -> Shape:
    """Bowl: a shallow lathed dish."""
    r = rng.uniform(0.07, 0.11)
    col = pick(rng, CERAMIC + WOOD[:2])
    b = _mb(detail)
    b.lathe(0, 0, [(r * 0.45, 0), (r * 0.8, r * 0.25), (r, r * 0.6)], col, top_color=col * 0.75)
    return b.build("bowl")


def box(rng: np.random.Generator, detail: int = 1, *, small: bool = False) -> Shape:
    """Cardboard or storage box with a tape strip across the lid."""
    s = rng.uniform(0.15, 0.28) if small else rng.uniform(0.3, 0.55)
    sx, sy, h = s * rng.uniform(0.7, 1.0), s, s * rng.uniform(0.55, 0.9)
    col = pick(rng, [(185, 145, 95), (200, 160, 110), (230, 230, 225), (70, 90, 140)])
    b = _mb(detail)
    b.box((-sx / 2, -sy / 2, 0), (sx / 2, sy / 2, h), col)
    b.box((-sx / 2 - 0.001, -0.025, h - 0.03), (sx / 2 + 0.001, 0.025, h + 0.002), col * 0.75)
    return b.build("box")


def pillow(rng: np.random.Generator, detail: int = 1, *, small: bool = False) -> Shape:
    """Pillow: a flattened superellipsoid; ``small`` = a square cushion (sofas)."""
    if small:
        sx = sy = rng.uniform(0.36, 0.44)
        h = rng.uniform(0.1, 0.14)
    else:
        sx, sy, h = rng.uniform(0.35, 0.45), rng.uniform(0.45, 0.65), rng.uniform(0.12, 0.16)
    b = _mb(detail)
    b.blob((0, 0, h / 2), (sx / 2, sy / 2, h / 2), pick(rng, FABRIC + WHITE), exponent=0.45,
           segments=12 * max(1, detail))
    return b.build("pillow")


def trash_can(rng: np.random.Generator, detail: int = 1) -> Shape:
    """Round bin with a dark inside and a rim."""
    r, h = rng.uniform(0.12, 0.18), rng.uniform(0.3, 0.48)
    col = pick(rng, METAL + PAINT[2:5])
    b = _mb(detail)
    b.frustum(0, 0, 0, h - 0.02, r * 0.85, r, col, top_color=DARK)
    b.frustum(0, 0, h - 0.02, h, r * 1.03, r * 1.03, col * 0.8, top_color=DARK)
    return b.build("trash can")


def picture(rng: np.random.Generator, detail: int = 1) -> Shape:
    """Framed picture: a frame with a canvas of a few coloured blocks; hangs on a wall."""
    w, h = rng.uniform(0.4, 1.0), rng.uniform(0.3, 0.8)
    frame = pick(rng, WOOD + [(30, 30, 30), (220, 200, 150)])
    b = _mb(detail)
    b.box((-0.015, -w / 2, 0), (0.015, w / 2, h), frame)
    nu, nv = int(rng.integers(2, 5)), int(rng.integers(2, 4))
    b.grid((0.0151, -w / 2 + 0.04, 0.04), (0, w - 0.08, 0), (0, 0, h - 0.08), nu, nv, pick(rng, COVERS),
           jitter=0.35, rng=rng)
    return b.build("picture")


def clock(rng: np.random.Generator, detail: int = 1) -> Shape:
    """Round wall clock with hands; the face points at +x."""
    r = rng.uniform(0.12, 0.18)
    b = _mb(detail)
    b.frustum(0, 0, 0, 0.04, r, r, pick(rng, [(30, 30, 30), (180, 140, 90), (200, 200, 205)]),
              top_color=(245, 245, 240), segments=16 * max(1, detail))
    b.box((-0.004, -0.004, 0.04), (0.004, r * 0.75, 0.045), DARK)
    b.box((-0.004, -0.004, 0.04), (r * 0.5, 0.004, 0.046), DARK)
    b.transform_since(0, rot_axis("y", np.pi / 2))  # the face (+z) turns to +x
    return b.build("clock")


def curtain(rng: np.random.Generator, detail: int = 1, *, height: float = 2.3) -> Shape:
    """Pleated curtain panel hanging from a rail (height set by the room)."""
    w = rng.uniform(0.5, 0.9)
    col = pick(rng, FABRIC + WHITE)
    b = _mb(detail)
    n = max(4, int(w / 0.08))
    for k in range(n):
        y0 = -w / 2 + k * w / n
        x0 = 0.0 if k % 2 == 0 else 0.035
        b.box((x0, y0, 0.03), (x0 + 0.02, y0 + w / n, height), col * (1.0 if k % 2 == 0 else 0.9))
    b.box((-0.01, -w / 2 - 0.03, height), (0.07, w / 2 + 0.03, height + 0.03), METAL[1])
    return b.build("curtain")


def window(rng: np.random.Generator, detail: int = 1, *, height: float = 1.3) -> Shape:
    """Window: a frame with cross bars around pale glass, slightly proud of the wall."""
    w = rng.uniform(0.9, 1.6)
    col = pick(rng, WHITE + WOOD[:1], 0.02)
    b = _mb(detail)
    b.box((0, -w / 2, 0), (0.005, w / 2, height), (170, 200, 225))
    for y0, y1, z0, z1 in ((-w / 2, -w / 2 + 0.06, 0, height), (w / 2 - 0.06, w / 2, 0, height),
                           (-w / 2, w / 2, 0, 0.06), (-w / 2, w / 2, height - 0.06, height),
                           (-0.025, 0.025, 0, height), (-w / 2, w / 2, height / 2 - 0.02, height / 2 + 0.02)):
        b.box((0.005, y0, z0), (0.04, y1, z1), col)
    b.box((0.0, -w / 2 - 0.03, -0.03), (0.14, w / 2 + 0.03, 0.0), col * 0.95)  # sill
    return b.build("window")


def door(rng: np.random.Generator, detail: int = 1) -> Shape:
    """Door: panel in a frame with a handle."""
    w, h = rng.uniform(0.8, 0.92), rng.uniform(2.0, 2.1)
    col = pick(rng, WOOD + WHITE)
    b = _mb(detail)
    b.box((0, -w / 2, 0), (0.04, w / 2, h), col * 0.9)
    b.box((0.04, -w / 2 + 0.06, 0.0), (0.05, w / 2 - 0.06, h - 0.06), col)
    b.box((0.05, w / 2 - 0.16, 0.98), (0.1, w / 2 - 0.1, 1.02), METAL[0])
    return b.build("door")


def rug(rng: np.random.Generator, detail: int = 1) -> Shape:
    """Flat rug with a border."""
    sx, sy = rng.uniform(1.2, 1.8), rng.uniform(1.6, 2.4)
    col = pick(rng, FABRIC)
    b = _mb(detail)
    b.box((-sx / 2, -sy / 2, 0), (sx / 2, sy / 2, 0.01), col * 0.8)
    b.grid((-sx / 2 + 0.12, -sy / 2 + 0.12, 0.0105), (sx - 0.24, 0, 0), (0, sy - 0.24, 0), 4, 6, col,
           jitter=0.12, rng=rng)
    return b.build("rug")


def microwave(rng: np.random.Generator, detail: int = 1) -> Shape:
    """Microwave oven with a dark door window and a control panel."""
    sx, sy, h = rng.uniform(0.34, 0.4), rng.uniform(0.45, 0.52), rng.uniform(0.26, 0.3)
    col = pick(rng, WHITE + METAL[:2], 0.03)
    b = _mb(detail)
    b.box((-sx / 2, -sy / 2, 0), (sx / 2 - 0.01, sy / 2, h), col)
    b.box((sx / 2 - 0.01, -sy / 2 + 0.02, 0.03), (sx / 2, sy / 2 - 0.14, h - 0.03), col, front=DARK)
    b.box((sx / 2 - 0.01, sy / 2 - 0.12, 0.03), (sx / 2, sy / 2 - 0.02, h - 0.03), col * 0.8)
    return b.build("microwave")


def ceiling_light(rng: np.random.Generator, detail: int = 1) -> Shape:
    """Pendant light: ceiling canopy, cord and a shade or a globe (hangs with its top at the ceiling)."""
    drop = rng.uniform(0.3, 0.6)
    metal = pick(rng, METAL + [(30, 30, 32)])
    b = _mb(detail)
    b.frustum(0, 0, drop - 0.03, drop, 0.06, 0.06, metal)
    if rng.uniform() < 0.5:
        r = rng.uniform(0.15, 0.25)
        b.frustum(0, 0, 0.1, drop - 0.03, 0.006, 0.006, DARK, segments=6)
        b.frustum(0, 0, 0, 0.14, r, r * 0.35, pick(rng, [(240, 230, 200), (60, 60, 65), (200, 60, 50)]),
                  top_color=(40, 40, 40))
    else:
        r = rng.uniform(0.1, 0.16)
        b.frustum(0, 0, 2 * r - 0.01, drop - 0.03, 0.006, 0.006, DARK, segments=6)
        b.blob((0, 0, r), (r, r, r), (245, 242, 230), segments=12 * max(1, detail))
    return b.build("ceiling light")


BUILDERS = {
    "ceiling light": ceiling_light,
    "lamp": lamp, "plant": plant, "tv": tv, "monitor": monitor, "keyboard": keyboard, "laptop": laptop,
    "book": book, "cup": cup, "bottle": bottle, "vase": vase, "bowl": bowl, "box": box, "pillow": pillow,
    "trash can": trash_can, "picture": picture, "clock": clock, "curtain": curtain, "window": window,
    "door": door, "rug": rug, "microwave": microwave,
}

__all__ = ["BUILDERS", "MeshBuilder"]
