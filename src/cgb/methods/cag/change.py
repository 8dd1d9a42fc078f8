"""Change detection against memory: is an object still where the memory frame showed it?

The robot revisits the pose of a memory frame and compares today's depth with
the remembered one on the object's points. Only geometry is used (depth, poses,
intrinsics), so the check costs no VLM call and has no VLM error:

1. the object's remembered points (N, 3), world metres, are projected into the
   memory frame; the ones the memory frame itself sees there (its depth agrees
   with theirs) are the object's surface as seen from that pose;
2. those are projected into today's frame from the same (or any) pose and
   today's depth at each pixel is compared with the point's depth:
   *agree* within the depth tolerance and of the remembered colour (L1
   distance over RGB, after the exposure gain, within the colour tolerance:
   a flat object slid along a table leaves a surface at nearly the same
   depth, but not of the same colour); both tolerances are fixed or measured
   per episode on what cannot move (``cag.tolerance``); *farther* (or no depth)
   means the surface is gone from there - the object moved away or was
   removed; *nearer* means something now stands in front of it.
3. verdict: ``unchanged`` when at least ``min_agree`` of the points agree,
   ``changed`` when at least ``min_gone`` are farther, ``occluded`` when
   nearer surfaces hide most of it, ``unseen`` when fewer than ``min_points``
   of the points fall inside today's image.

A moved object whose old place is now covered by another object of similar
depth would pass as unchanged; the detector check in ``cag.agent`` (a
target-class object must still be detected there) catches most of those.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cgb.frame import Frame
from cgb.methods.cag.tolerance import Tolerance

DEFAULT = Tolerance()
"""The fixed tolerances: 3 cm or 2% of the depth, 60 levels of L1 colour, no gain."""

UNCHANGED, CHANGED, OCCLUDED, UNSEEN = "unchanged", "changed", "occluded", "unseen"


@dataclass(frozen=True)
class DepthCheck:
    """Outcome of comparing an object's remembered surface with today's depth."""

    verdict: str
    """'unchanged', 'changed', 'occluded' or 'unseen'."""
    points: int
    """Remembered surface points tested (inside both images, seen by memory)."""
    agree: float
    """Share of them whose depth today agrees."""
    farther: float
    """Share where today's surface is farther away or missing (the object left)."""
    nearer: float
    """Share hidden by a nearer surface today."""

    def to_dict(self) -> dict[str, float | int | str]:
        return {"verdict": self.verdict, "points": self.points, "agree": round(self.agree, 3),
                "farther": round(self.farther, 3), "nearer": round(self.nearer, 3)}


def _depth_at(points: np.ndarray, frame: Frame) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(inside (N,) bool, point depth z (N,), frame depth at the pixel (N,), 0 outside,
    frame colour at the pixel (N, 3) int, 0 outside)."""
    k = frame.intrinsics
    uv, z = k.project(points, frame.pose)
    inside = k.in_image(uv, z)
    d = np.zeros(len(points), np.float64)
    rgb = np.zeros((len(points), 3), np.int32)
    if inside.any():
        px = np.rint(uv[inside]).astype(np.int64)
        d[inside] = frame.depth[px[:, 1], px[:, 0]]
        rgb[inside] = frame.rgb[px[:, 1], px[:, 0]]
    return inside, z, d, rgb


def surface_seen_from(points: np.ndarray, frame: Frame, tol: Tolerance = DEFAULT) -> tuple[np.ndarray, np.ndarray]:
    """The (M, 3) subset of ``points`` that ``frame`` sees (inside, in front, depth agrees) and
    the (M, 3) colours ``frame`` shows there."""
    p = np.asarray(points, np.float64).reshape(-1, 3)
    if len(p) == 0:
        return p, np.zeros((0, 3), np.int32)
    inside, z, d, rgb = _depth_at(p, frame)
    ok = inside & (d > 0) & (np.abs(d - z) <= tol.depth(z))
    return p[ok], rgb[ok]


def compare_depth(
    points: np.ndarray,
    before: Frame,
    after: Frame,
    tol: Tolerance = DEFAULT,
    *,
    before_is_memory: bool = True,
    min_points: int = 20,
    min_agree: float = 0.6,
    min_gone: float = 0.4,
    max_points: int = 4000,
) -> DepthCheck:
    """Is the object of ``points`` (its remembered cloud) where ``before`` showed it, in ``after``?

    ``before``: the memory frame; ``after``: today's observation (normally at
    ``before``'s pose; any pose works, the test is per point). ``tol``: depth and
    colour tolerances (``cag.tolerance``: fixed, or measured on what cannot move);
    its colour gain maps memory's colours to today's, so ``before_is_memory=False``
    says the two frames are the other way round. See the module docstring for the verdicts.
    """
    p = np.asarray(points, np.float64).reshape(-1, 3)
    if len(p) > max_points:
        p = p[:: int(np.ceil(len(p) / max_points))]
    seen, colour = surface_seen_from(p, before, tol)
    if len(seen) == 0:
        return DepthCheck(UNSEEN, 0, 0.0, 0.0, 0.0)
    inside, z, d, rgb = _depth_at(tol.today(seen) if before_is_memory else tol.memory(seen), after)
    n = int(inside.sum())
    if n < min_points:
        return DepthCheck(UNSEEN, n, 0.0, 0.0, 0.0)
    z, d, rgb, colour = z[inside], d[inside], rgb[inside], colour[inside]
    t = tol.depth(z)
    same = tol.same_colour(colour, rgb) if before_is_memory else tol.same_colour(rgb, colour)
    agree = float(np.mean((d > 0) & (np.abs(d - z) <= t) & same))
    farther = float(np.mean((d <= 0) | (d > z + t)))
    nearer = float(np.mean((d > 0) & (d < z - t)))
    if agree >= min_agree:
        verdict = UNCHANGED
    elif farther >= min_gone:
        verdict = CHANGED
    elif nearer > farther:
        verdict = OCCLUDED
    else:
        verdict = CHANGED
    return DepthCheck(verdict, n, agree, farther, nearer)


def new_surface_share(points: np.ndarray, now: Frame, memory: Frame, tol: Tolerance = DEFAULT) -> float:
    """Share of today's ``points`` (an object seen in ``now``) that ``memory`` did not have there.

    Each point today is projected into the memory frame; where the remembered
    depth disagrees with it (nothing there, or another surface), the point is
    new. Near 1: the object arrived since (moved in or added); near 0: it stood
    there in memory too. Points outside the memory image are not counted
    (returns 0.0 when none is inside).
    """
    p = np.asarray(points, np.float64).reshape(-1, 3)
    if len(p) == 0:
        return 0.0
    inside, z, d, rgb = _depth_at(tol.memory(p), memory)
    if not inside.any():
        return 0.0
    _, _, _, now_rgb = _depth_at(p[inside], now)
    z, d, rgb = z[inside], d[inside], rgb[inside]
    same = (d > 0) & (np.abs(d - z) <= tol.depth(z)) & tol.same_colour(rgb, now_rgb)
    return float(np.mean(~same))
