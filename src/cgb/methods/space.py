"""Free space as remembered: the room's extent and furniture footprints from memory depth.

MCG's action policies generate poses (back-offs, moves toward the room centre,
rings around a target). A robot can only take poses it can physically reach,
so every generated pose is checked against what memory shows:

* the room is the x-y region covered by memory points (2nd..98th percentile,
  shrunk by ``wall_margin``), the floor at the 1st height percentile;
* an occupancy grid (``cell`` metres) marks cells where memory saw points
  between ``obstacle_low`` and ``obstacle_high`` above the floor (furniture;
  walls fall outside the shrunk extent);
* a position is valid when it lies inside the room and its cell is free.
  ``make_valid`` pulls an invalid position toward the room centre along a
  straight line until it is valid (or returns the centre).

Only memory frames (free to read) are used; the current scene may differ, which
is the point of the benchmark.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

import numpy as np

from cgb.env.preview import PREVIEW_STRIDE, preview, preview_intrinsics, subsample
from cgb.frame import Frame
from cgb.geometry import Pose
from cgb.once import OnceLRU

_MAPS = OnceLRU(32)
"""Free-space maps by (memory token, parameters): a few KB each."""


@dataclass
class FreeSpace:
    """Room extent and occupancy estimated from memory."""

    lo: np.ndarray
    """(2,) lower x-y corner of the walkable room, metres."""
    hi: np.ndarray
    """(2,) upper x-y corner of the walkable room, metres."""
    occupied: np.ndarray
    """(nx, ny) bool occupancy grid over [lo, hi]."""
    cell: float
    """Grid cell size, metres."""
    floor_z: float = 0.0
    """Floor height, metres."""

    @property
    def centre(self) -> np.ndarray:
        """(2,) x-y centre of the room."""
        return (self.lo + self.hi) / 2

    def is_free(self, xy: np.ndarray) -> bool:
        xy = np.asarray(xy, float)[:2]
        if np.any(xy < self.lo) or np.any(xy > self.hi):
            return False
        ij = np.minimum(((xy - self.lo) / self.cell).astype(int), np.array(self.occupied.shape) - 1)
        return not bool(self.occupied[ij[0], ij[1]])

    def make_valid(self, position: np.ndarray, steps: int = 20) -> np.ndarray:
        """The first valid point on the segment from ``position`` to the centre (z kept)."""
        p = np.asarray(position, float).copy()
        c = self.centre
        for t in np.linspace(0, 1, steps + 1):
            xy = (1 - t) * p[:2] + t * c
            if self.is_free(xy):
                return np.r_[xy, p[2]]
        return np.r_[c, p[2]]

    def valid_pose(self, pose: Pose) -> Pose:
        """``pose`` moved to a valid position (orientation kept)."""
        pos = pose.position
        return pose if self.is_free(pos[:2]) else pose.moved_to(self.make_valid(pos))

    @classmethod
    def of_memory(cls, memory: Any, **params: Any) -> FreeSpace:
        """``from_frames(memory)``, computed once per stored memory (``MemoryView.token``) and params.

        Every episode on one previous scan gets the same map; the first pays for it.
        """
        token = getattr(memory, "token", None)
        if token is None:
            return cls.from_frames(list(memory), **params)
        # Episodes starting together on one memory wait for the first to compute it.
        key = (token, tuple(sorted(params.items())))
        shared = _MAPS.get_or(key, lambda: cls.from_frames(memory, **params))
        return copy.deepcopy(shared)  # an episode may not alter another's map

    @classmethod
    def from_frames(
        cls, frames: list[Frame], *, cell: float = 0.2, wall_margin: float = 0.3,
        obstacle_low: float = 0.15, obstacle_high: float = 1.9, stride: int = 8,
    ) -> FreeSpace:
        """Estimate from memory frames' depth (every ``stride``-th pixel for speed)."""
        pts = []
        step = max(1, stride // PREVIEW_STRIDE)  # previews already keep every PREVIEW_STRIDE-th pixel
        for f in frames:
            p = preview(f)
            d = subsample(p.depth, step)
            pts.append(preview_intrinsics(p.intrinsics, step).backproject(d, f.pose))
        if not pts or sum(len(p) for p in pts) < 10:
            raise ValueError("FreeSpace: memory has too few depth points to estimate the room")
        p = np.concatenate(pts)
        del pts  # 300 frames of points: do not hold them twice
        floor = float(np.percentile(p[:, 2], 1))
        lo, hi = np.percentile(p[:, :2], [2, 98], axis=0).astype(p.dtype)  # one partition for both
        lo, hi = lo + wall_margin, hi - wall_margin
        if np.any(hi <= lo):
            mid = (lo + hi) / 2
            lo, hi = mid - 0.1, mid + 0.1
        shape = np.maximum(np.ceil((hi - lo) / cell).astype(int), 1)
        h = p[:, 2] - floor
        obst = p[(h > obstacle_low) & (h < obstacle_high)][:, :2]
        inside = np.all((obst >= lo) & (obst <= hi), axis=1)
        ij = ((obst[inside] - lo) / cell).astype(int)
        ij = np.minimum(ij, shape - 1)
        counts = np.bincount(ij[:, 0] * shape[1] + ij[:, 1], minlength=int(shape[0] * shape[1])).reshape(shape)
        occ = counts >= 3  # a few points: not a stray pixel
        return cls(lo, hi, occ, cell, floor)
