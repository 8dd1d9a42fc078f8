"""A coarse 3D sanity check of a chosen target against the query's relation.

The VLM resolves the relation; this only catches answers that cannot be right
given the clouds the robot perceived, so that a wrong pick (another image, a
look-alike) is re-asked instead of trusted. The rules are deliberately loose
(our own, not the benchmark's description rules) - they reject, they never
choose:

* up (on, above): the target's bottom is not below the anchor's top by more
  than ``slack``, and the footprints (x-y extents grown by ``margin``) overlap;
* down (supporting, below): the mirror image;
* near / far: the target is (within ``slack``) the nearest / farthest of the
  remembered target-class objects from the anchor (distance from each object's
  centre to the anchor's cloud);
* between: the target's centre projects onto the segment between the two
  anchors and lies within ``margin`` plus a third of their distance from it.

Anything else (no anchor cloud, unknown direction) passes.
"""

from __future__ import annotations

import numpy as np


def _dist_to_cloud(p: np.ndarray, cloud: np.ndarray) -> float:
    """Horizontal distance from point ``p`` (3,) to the nearest point of ``cloud`` (N, 3)."""
    return float(np.min(np.linalg.norm(cloud[:, :2] - p[None, :2], axis=1)))


def plausible(
    direction: str, target: np.ndarray, anchors: list[np.ndarray], others: list[np.ndarray] | None = None, *,
    slack: float = 0.1, margin: float = 0.15, rank_slack: float = 0.3,
) -> bool:
    """May ``target`` (N, 3) stand in ``direction`` to ``anchors`` (clouds)? ``others``: (3,) centres
    of the other remembered target-class objects (for near / far)."""
    t = np.asarray(target, np.float64).reshape(-1, 3)
    anchors = [np.asarray(a, np.float64).reshape(-1, 3) for a in anchors if len(a)]
    if len(t) == 0 or not anchors:
        return True
    a = anchors[0]
    t_lo, t_hi, tc = t.min(axis=0), t.max(axis=0), t.mean(axis=0)
    a_lo, a_hi, ac = a.min(axis=0), a.max(axis=0), a.mean(axis=0)
    overlap = bool(np.all(t_lo[:2] <= a_hi[:2] + margin) and np.all(a_lo[:2] <= t_hi[:2] + margin))
    if direction == "up":
        return bool(t_lo[2] >= a_hi[2] - slack and overlap)
    if direction == "down":
        return bool(a_lo[2] >= t_hi[2] - slack and overlap)
    if direction in ("near", "far"):
        rivals = [np.asarray(o, np.float64).reshape(3) for o in (others or [])]
        if not rivals:
            return True
        d_t = _dist_to_cloud(tc, a)
        d = [_dist_to_cloud(o, a) for o in rivals]
        return bool(d_t <= min(d) + rank_slack if direction == "near" else d_t >= max(d) - rank_slack)
    if direction == "between" and len(anchors) >= 2:
        p, q = ac[:2], anchors[1].mean(axis=0)[:2]
        seg = q - p
        length = float(np.linalg.norm(seg))
        if length < 1e-6:
            return True
        s = float((tc[:2] - p) @ seg) / length**2
        off = float(np.linalg.norm(tc[:2] - (p + s * seg)))
        return bool(-0.1 <= s <= 1.1 and off <= margin + length / 3)
    return True
