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

Measured with ``benchmarks/projection.py`` (a synthetic room,
``generate_scene(3)``, 8 views at 1.4 m pitched 20 degrees down): share of
rendered pixels kept, mean / min over instances; "interior" = pixels whose
5-pixel row window shows one instance; "edge gone" = pixels beside a depth
step of more than 5 cm (outside such windows) that are removed. (Numbers
from the generator as of this writing; re-run the script for current ones.)

=========  =============  ===========  ===========  ========  =========
size       rule           objects      structure    interior  edge gone
=========  =============  ===========  ===========  ========  =========
1296x968   stated 10 mm   0.964 0.736  0.995 0.965  0.9969    1.000
1296x968   planar (2 mm)  0.964 0.736  0.995 0.965  0.9977    1.000
320x240    stated 10 mm   0.833 0.182  0.937 0.784  0.947     0.999
320x240    planar (2 mm)  0.868 0.575  0.976 0.870  0.986     0.998
160x120    stated 10 mm   0.557 0.000  0.614 0.002  0.680     1.000
160x120    planar (2 mm)  0.676 0.026  0.935 0.635  0.960     1.000
=========  =============  ===========  ===========  ========  =========

At full resolution the two rules are the same in practice; at reduced
resolutions (as in fast test runs) the stated rule erases most slanted
walls and small objects, the planar rule keeps them. Both remove >= 99.8%
of the pixels next to a depth step and every planted flying pixel (tests). Small objects
still lose a lot at low resolution: their rims are most of them.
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
    Vectorised; the planar test runs only on the pixels the jump test flags.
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
    pair = valid[:, 1:] & valid[:, :-1]
    big = pair & (np.abs(d[:, 1:] - d[:, :-1]) > np.float32(max_jump))
    bad = d <= min_depth
    bad[:, 1:] |= big  # a large step to the left neighbour
    bad[:, :-1] |= big  # ... or to the right one
    if max_bend is not None and w >= 5:
        rows, cols = np.nonzero(big[:, 1:] | big[:, :-1])  # flagged pixels 1..W-2, as index - 1
        cols = cols + 1
        sel = (cols >= 2) & (cols <= w - 3)
        rows, cols = rows[sel], cols[sel]
        if len(rows):
            keep = _planar(d, rows, cols, max_bend)
            bad[rows[keep], cols[keep]] = d[rows[keep], cols[keep]] <= min_depth
        # Border columns 0 and W-1 keep their flags: they are never planar.
    has_side = np.zeros((h, w), bool)
    has_side[:, 1:] = valid[:, :-1]
    has_side[:, :-1] |= valid[:, 1:]
    bad |= ~has_side
    out[bad] = 0
    return out


def _planar(d: np.ndarray, rows: np.ndarray, cols: np.ndarray, max_bend: float) -> np.ndarray:
    """(N,) bool: the 5-pixel row windows centred on (rows, cols) are valid and even in inverse depth."""
    win = d[rows[:, None], cols[:, None] + np.arange(-2, 3)].astype(np.float64)  # (N, 5)
    ok = np.all(win > 0, axis=1)
    with np.errstate(divide="ignore"):
        inv = 1.0 / np.where(win > 0, win, 1.0)
    steps = np.diff(inv, axis=1)
    spread = steps.max(axis=1) - steps.min(axis=1)
    # An error of e metres at depth z is about e / z**2 in inverse depth.
    return ok & (spread * win[:, 2] ** 2 <= max_bend)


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
