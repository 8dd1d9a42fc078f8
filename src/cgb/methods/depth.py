"""Depth denoising before back-projection (VLM-Grounder's rule, tuned for rendered depth).

VLM-Grounder zeroes a depth pixel when it is nearer than 0.25 m, when both
horizontal neighbours have no depth, or when it differs by more than 10 mm
from either horizontal neighbour. On a depth sensor this removes the "flying
pixels" smeared across depth edges; on any depth image it also removes the
one-pixel rims on both sides of an edge, so a segmentation mask that bleeds a
pixel over an object's outline does not drag background points into the
object's cloud.

A fixed 10 mm jump also removes surfaces seen at grazing angles: a plane at
incidence angle theta changes depth by about ``z * tan(theta) / fx`` per
pixel, which at 1296 px (fx 1170) and 3 m reaches 10 mm at 75 degrees, and at
160 px (fx 144) already at 25 degrees. So ``denoise_depth`` spares pixels on a
locally planar surface: the five pixels centred on it are valid and step
evenly in inverse depth (which is affine in u on any plane), within
``max_bend`` metres. A depth edge makes one step large and the next small, so
both rims of an edge still go, and so do flying pixels between two surfaces;
a slanted plane stays. ``max_bend=None`` is the rule exactly as stated.

Measured on rendered box rooms (``cgb.render.testing.box_room``, 4 views,
``benchmarks/projection.py`` prints the same table), share of pixels kept:

=========  =============  ===========  ==========  ======================
size       rule           objects      walls/floor  pixels >= 2 px from an
                          (mean, min)  (mean, min)  instance edge
=========  =============  ===========  ==========  ======================
1296x968   stated 10 mm   0.978 0.842  0.999 0.997  0.9985
1296x968   planar (2 mm)  0.985 0.937  0.999 0.997  0.9998
320x240    stated 10 mm   0.799 0.363  0.553 0.000  0.656
320x240    planar (2 mm)  0.907 0.762  0.969 0.887  0.995
160x120    stated 10 mm   0.305 0.000  0.375 0.000  0.413
160x120    planar (2 mm)  0.705 0.067  0.924 0.775  0.982
=========  =============  ===========  ==========  ======================

Both rules remove every planted flying pixel (a pixel at a >5 cm depth step
set to a mix of its two sides) and 97% of the pixels beside a depth step at
1296x968; the planar rule keeps what the stated rule erases on slanted
walls and object sides, which matters most at reduced resolutions.
"""

from __future__ import annotations

import numpy as np


def denoise_depth(
    depth: np.ndarray,
    *,
    min_depth: float = 0.25,
    max_jump: float = 0.010,
    max_bend: float | None = 0.002,
) -> np.ndarray:
    """A copy of ``depth`` with unreliable pixels set to 0.

    ``depth``: (H, W) float metres, 0 = no hit. A pixel becomes 0 when

    - its depth is <= ``min_depth`` metres, or
    - both horizontal neighbours are 0 (an isolated pixel), or
    - it differs by more than ``max_jump`` metres from a valid (non-zero)
      horizontal neighbour, unless ``max_bend`` is set and the pixel lies on
      a locally planar surface: the five pixels centred on it are valid and
      their inverse depths (affine in u on any plane) step evenly, within
      ``max_bend`` metres expressed at the pixel's depth.

    Pixels at the left/right image border have one neighbour; only that one
    is compared (and they are never "planar"). Returns (H, W) float32.
    Vectorised, no per-pixel loops.
    """
    d = np.asarray(depth, dtype=np.float32)
    if d.ndim != 2:
        raise ValueError(f"denoise_depth: expected an (H, W) depth image, got shape {d.shape}")
    h, w = d.shape
    out = d.copy()
    if w < 2:
        out[d <= min_depth] = 0
        return out
    valid = d > 0
    pair_ok = valid[:, 1:] & valid[:, :-1]
    big = pair_ok & (np.abs(d[:, 1:] - d[:, :-1]) > max_jump)
    jump = np.zeros((h, w), bool)
    jump[:, 1:] |= big  # step to the left neighbour
    jump[:, :-1] |= big  # step to the right neighbour
    if max_bend is not None and w >= 5:
        jump &= ~_planar(d, valid, max_bend)
    has_l = np.zeros((h, w), bool)
    has_r = np.zeros((h, w), bool)
    has_l[:, 1:] = valid[:, :-1]
    has_r[:, :-1] = valid[:, 1:]
    isolated = ~(has_l | has_r)
    out[(d <= min_depth) | isolated | jump] = 0
    return out


def _planar(d: np.ndarray, valid: np.ndarray, max_bend: float) -> np.ndarray:
    """(H, W) bool: the 5-pixel row window centred here is valid and even in inverse depth."""
    h, w = d.shape
    with np.errstate(divide="ignore"):
        inv = np.where(valid, 1.0 / d.astype(np.float64), 0.0)
    steps = inv[:, 1:] - inv[:, :-1]  # (H, W-1); steps[:, j] is between pixels j and j+1
    win = np.stack([steps[:, k : w - 4 + k] for k in range(4)])  # (4, H, W-4) for centres 2..W-3
    spread = win.max(axis=0) - win.min(axis=0)
    ok5 = np.stack([valid[:, k : w - 4 + k] for k in range(5)]).all(axis=0)
    z = d[:, 2 : w - 2].astype(np.float64)
    # An error of e metres at depth z is about e / z**2 in inverse depth.
    planar = np.zeros((h, w), bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        planar[:, 2 : w - 2] = ok5 & (spread * z * z <= max_bend)
    return planar


def depth_edge_mask(depth: np.ndarray, *, jump: float = 0.05) -> np.ndarray:
    """(H, W) bool: pixels with a horizontal neighbour more than ``jump`` metres nearer/farther.

    A diagnostic for measuring what ``denoise_depth`` removes at depth edges.
    """
    d = np.asarray(depth, dtype=np.float32)
    edge = np.zeros(d.shape, bool)
    diff = np.abs(d[:, 1:] - d[:, :-1]) > jump
    edge[:, 1:] |= diff
    edge[:, :-1] |= diff
    return edge
