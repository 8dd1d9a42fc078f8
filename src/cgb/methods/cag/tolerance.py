"""How much memory and today may disagree where nothing changed: measured on what cannot move.

Memory is another day's reconstruction of the room: its surfaces are noisy,
its texture has that day's exposure and white balance, and its frame is
registered to today's only approximately. A change check with tolerances tuned
to exact copies would call every remembered object moved. So CAG measures the
disagreement itself, at the first pose it revisits:

- alignment: the memory frame's depth is registered onto today's view at the
  same pose (point-to-plane ICP, the 80% closest pairs within 10 cm): the
  correction (``Tolerance.to_today``) moves remembered points to where today's
  frames have them, before any comparison and in the memory-built box;
- residuals: after that, the two are compared on the surfaces that cannot have
  moved, the floor (world z below ``FLOOR_BAND``) and the walls above the
  furniture (z above ``WALL_BAND``), or, when too few such pixels are in view,
  on the whole image (its 90% of smallest residuals: most of a room stays
  where it was).

- depth: the ``QUANTILE`` of |today's depth - memory's| there becomes the
  absolute tolerance (never below the configured floor, never above ``MAX_DEPTH_TOL``,
  so an object that moved by a few decimetres still reads as moved);
- colour: the per-channel gain between the two images (today / memory) is
  applied to memory's colours before comparing, and the ``QUANTILE`` of the
  remaining L1 difference becomes the colour tolerance (floor: the configured one,
  cap: ``MAX_COLOUR_TOL``).

Nothing here reads how the benchmark was made; a method sees only the frames.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from cgb.frame import Frame
from cgb.geometry.registration import depth_points_and_normals, icp_point_to_plane

FLOOR_BAND = 0.03
"""World points below this height (m) are the floor (T_s: z = 0 on the floor)."""
WALL_BAND = 2.1
"""World points above this height (m) are walls or ceiling: above the furniture."""
MIN_PIXELS = 300
"""Fewer structure pixels than this in both views: calibrate on the whole image instead."""
QUANTILE = 0.9
"""The share of unchanged surface that must agree within the tolerance."""
MAX_DEPTH_TOL = 0.12
"""Largest depth tolerance, metres: a moved object still shows."""
MAX_COLOUR_TOL = 150.0
"""Largest colour tolerance (L1 over RGB, 0-765)."""
GAIN_RANGE = (0.5, 2.0)
"""Per-channel gains outside this are not an exposure change (a wrong calibration): ignored."""
STRIDE = 4
"""Pixel step of the memory view's points in the alignment (today's: half of it)."""
MAX_SHIFT = 0.15
"""Largest alignment correction accepted, metres ..."""
MAX_TURN_DEG = 5.0
"""... and degrees."""


@dataclass(frozen=True, eq=False)
class Tolerance:
    """Tolerances of a depth / colour comparison between memory and today."""

    depth_abs: float = 0.03
    """Agreement tolerance, metres ..."""
    depth_rel: float = 0.02
    """... or this share of the depth, if larger."""
    colour: float = 60.0
    """Colour tolerance, L1 over RGB (0-765) after ``gain``; 0 = depth only."""
    gain: tuple[float, float, float] = (1.0, 1.0, 1.0)
    """Today's colour over memory's, per channel (an exposure / white-balance change)."""
    source: str = "fixed"
    """'fixed' (the configured values), 'structure' or 'image' (what it was measured on)."""
    to_today: np.ndarray = field(default_factory=lambda: np.eye(4))
    """(4, 4) map from memory's world to today's: the registration error between the two
    reconstructions, as ICP of a remembered view onto today's at the same pose found it."""

    def today(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) remembered points where today's frames have them."""
        m = self.to_today
        return np.asarray(points, np.float64) @ m[:3, :3].T + m[:3, 3]

    def memory(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) today's points where memory's frames have them."""
        m = np.linalg.inv(self.to_today)
        return np.asarray(points, np.float64) @ m[:3, :3].T + m[:3, 3]

    def depth(self, z: np.ndarray) -> np.ndarray:
        """(N,) tolerance at depths ``z`` (m)."""
        return np.maximum(self.depth_abs, self.depth_rel * np.abs(z))

    def same_colour(self, memory_rgb: np.ndarray, today_rgb: np.ndarray) -> np.ndarray:
        """(N,) bool: memory's colours (N, 3), brought to today's exposure, match today's within ``colour``."""
        if self.colour <= 0:
            return np.ones(len(memory_rgb), bool)
        expected = np.asarray(memory_rgb, np.float64) * np.asarray(self.gain)[None, :]
        return np.abs(expected - np.asarray(today_rgb, np.float64)).sum(axis=1) <= self.colour

    def to_dict(self) -> dict:
        m = self.to_today
        turn = float(np.degrees(np.arccos(np.clip((np.trace(m[:3, :3]) - 1) / 2, -1, 1))))
        return {"depth_abs": round(self.depth_abs, 4), "colour": round(self.colour, 1),
                "gain": [round(g, 3) for g in self.gain], "source": self.source,
                "shift": round(float(np.linalg.norm(m[:3, 3])), 4), "turn_deg": round(turn, 3)}


def _register(before: Frame, now: Frame) -> np.ndarray:
    """(4, 4) map from memory's world to today's, by ICP of ``before``'s depth onto ``now``'s (same pose).

    Rejected (identity) when the correction is implausibly large for a registration
    error (``MAX_SHIFT``, ``MAX_TURN_DEG``): then the view itself changed too much.
    """
    src, _, _ = depth_points_and_normals(before.depth, before.intrinsics, before.pose, stride=STRIDE)
    tgt, nrm, _ = depth_points_and_normals(now.depth, now.intrinsics, now.pose, stride=max(1, STRIDE // 2))
    if len(src) < MIN_PIXELS or len(tgt) < MIN_PIXELS:
        return np.eye(4)
    m = icp_point_to_plane(src, tgt, nrm, max_distance=0.1, trim=0.8)
    turn = np.degrees(np.arccos(np.clip((np.trace(m[:3, :3]) - 1) / 2, -1, 1)))
    return m if np.linalg.norm(m[:3, 3]) <= MAX_SHIFT and turn <= MAX_TURN_DEG else np.eye(4)


def _pairs(before: Frame, now: Frame, to_today: np.ndarray) -> tuple[np.ndarray, ...]:
    """Memory's pixels moved into today's view: (depth there today, their depth, memory rgb,
    today's rgb, world height), for the pixels both see."""
    vs, us = np.nonzero(before.depth > 0)
    step = max(1, len(vs) // 20000)
    vs, us = vs[::step], us[::step]
    pts = before.intrinsics.backproject_pixels(us, vs, before.depth[vs, us], before.pose).astype(np.float64)
    height = pts[:, 2].copy()
    pts = pts @ to_today[:3, :3].T + to_today[:3, 3]
    uv, z = now.intrinsics.project(pts, now.pose)
    inside = now.intrinsics.in_image(uv, z)
    px = np.rint(uv[inside]).astype(np.int64)
    d = now.depth[px[:, 1], px[:, 0]].astype(np.float64)
    seen = d > 0
    return (d[seen], z[inside][seen], before.rgb[vs, us][inside][seen], now.rgb[px[:, 1], px[:, 0]][seen],
            height[inside][seen])


def calibrate(before: Frame, now: Frame, floor: Tolerance) -> Tolerance:
    """Tolerances (and memory -> today alignment) measured between memory frame ``before``
    and today's ``now`` at the same pose.

    ``floor``: the configured tolerances, the least this returns. Frames of
    poses too far apart, or with too little in common, return ``floor``.
    """
    if np.linalg.norm(before.pose.position - now.pose.position) > 0.05:
        return floor
    to_today = _register(before, now)
    d, z, a_rgb, b_rgb, height = _pairs(before, now, to_today)
    if len(d) < MIN_PIXELS:
        return floor
    resid = np.abs(d - z)
    structure = (height < FLOOR_BAND) | (height > WALL_BAND)
    if structure.sum() >= MIN_PIXELS:
        keep, source = structure, "structure"
    else:
        keep, source = resid <= np.quantile(resid, 0.9), "image"  # the part of the image that stayed
    depth_abs = float(np.clip(np.quantile(resid[keep], QUANTILE), floor.depth_abs, MAX_DEPTH_TOL))
    a, b = a_rgb[keep].astype(np.float64), b_rgb[keep].astype(np.float64)
    gain = b.mean(axis=0) / np.maximum(a.mean(axis=0), 1.0)
    if np.any(gain < GAIN_RANGE[0]) or np.any(gain > GAIN_RANGE[1]):
        gain = np.ones(3)
    colour = floor.colour
    if floor.colour > 0:
        colour = float(np.clip(np.quantile(np.abs(a * gain[None, :] - b).sum(axis=1), QUANTILE),
                               floor.colour, MAX_COLOUR_TOL))
    return replace(floor, depth_abs=depth_abs, colour=colour, gain=tuple(float(g) for g in gain), source=source,
                   to_today=to_today)
