"""View selection by expected coverage, and view orders that minimise motion.

MCG refines every box with a fixed 16-view ring. Most of those views re-see
sides that are already known. Here the object is modelled by the box of what is
known of it (the reference cloud, or the cloud fused from memory views), its
five visible faces (no bottom: it stands on something) sampled on a grid, each
sample with the face's outward normal and a share of the faces' area. A view
*covers* a sample when the sample projects inside the image (away from the
border), lies 0.3 - ``max_range`` m in front of the camera, and the face turns
toward the camera (angle to the face normal below ``max_incidence_deg``);
frames already in hand (observations, or memory frames of an object verified
unchanged) must also see it unoccluded in their depth. Coverage = covered area
share.

``select_views`` picks candidate poses greedily by coverage gained per second
of motion (from wherever the robot will be), stopping when the coverage reaches
``target`` or no view adds ``min_gain``; ``order_poses`` orders a set of poses
to visit (nearest neighbour, then 2-opt) under the benchmark's motion cost
(horizontal distance at 0.5 m/s plus rotation at 1 rad/s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cgb.env.cost import ROTATION_SPEED, TRANSLATION_SPEED, step_cost
from cgb.frame import Frame
from cgb.geometry import Box3D, Intrinsics, Pose, look_at
from cgb.methods.policies import ring_radius
from cgb.methods.space import FreeSpace

#: Faces sampled: (axis, sign); the bottom face (z, -1) is left out.
FACES = ((0, -1.0), (0, 1.0), (1, -1.0), (1, 1.0), (2, 1.0))


@dataclass(frozen=True)
class Surface:
    """Samples on the visible faces of an object's box."""

    points: np.ndarray
    """(N, 3) float64 sample positions, world metres."""
    normals: np.ndarray
    """(N, 3) float64 outward unit normals."""
    weights: np.ndarray
    """(N,) float64 area shares, summing to 1."""


def box_surface(box: Box3D, *, per_face: int = 5, margin: float = 0.02) -> Surface:
    """``per_face`` x ``per_face`` samples on each face of ``box`` but the bottom, pushed out by ``margin`` m."""
    lo, hi = np.asarray(box.min, float), np.asarray(box.max, float)
    size = np.maximum(hi - lo, 1e-3)
    t = (np.arange(per_face) + 0.5) / per_face
    pts, normals, weights = [], [], []
    for axis, sign in FACES:
        a, b = [i for i in range(3) if i != axis]
        ua, ub = np.meshgrid(lo[a] + t * size[a], lo[b] + t * size[b], indexing="ij")
        p = np.zeros((per_face * per_face, 3))
        p[:, a], p[:, b] = ua.ravel(), ub.ravel()
        p[:, axis] = (hi[axis] if sign > 0 else lo[axis]) + sign * margin
        n = np.zeros(3)
        n[axis] = sign
        pts.append(p)
        normals.append(np.repeat(n[None], len(p), axis=0))
        weights.append(np.full(len(p), size[a] * size[b] / len(p)))
    w = np.concatenate(weights)
    return Surface(np.concatenate(pts), np.concatenate(normals), w / w.sum())


def covered(
    surface: Surface, pose: Pose, intrinsics: Intrinsics, depth: np.ndarray | None = None, *,
    border: float = 0.05, min_range: float = 0.3, max_range: float = 5.0, max_incidence_deg: float = 75.0,
    occlusion_tol: float = 0.15,
) -> np.ndarray:
    """(N,) bool: samples a camera at ``pose`` covers (with ``depth``: also unoccluded there)."""
    uv, z = intrinsics.project(surface.points, pose)
    w, h = intrinsics.width, intrinsics.height
    bu, bv = border * w, border * h
    ok = (z > min_range) & (z < max_range)
    ok &= (uv[:, 0] >= bu) & (uv[:, 0] <= w - 1 - bu) & (uv[:, 1] >= bv) & (uv[:, 1] <= h - 1 - bv)
    to_cam = pose.position[None] - surface.points
    to_cam /= np.maximum(np.linalg.norm(to_cam, axis=1, keepdims=True), 1e-9)
    ok &= np.sum(to_cam * surface.normals, axis=1) >= math.cos(math.radians(max_incidence_deg))
    if depth is not None and ok.any():
        px = np.rint(uv[ok]).astype(np.int64)
        d = depth[px[:, 1], px[:, 0]]
        # Unoccluded: the image shows nothing nearer than the face (a box sample sits just
        # outside the object, so the object's own surface is at or behind it).
        ok[np.nonzero(ok)[0]] = (d <= 0) | (d >= z[ok] - occlusion_tol)
    return ok


def coverage_of(surface: Surface, frames: list[Frame]) -> np.ndarray:
    """(N,) bool: samples covered by any of ``frames`` (their depth tests occlusion)."""
    seen = np.zeros(len(surface.points), bool)
    for f in frames:
        seen |= covered(surface, f.pose, f.intrinsics, f.depth)
    return seen


def motion_seconds(a: Pose, b: Pose) -> float:
    """Seconds of motion from ``a`` to ``b`` (horizontal distance at 0.5 m/s + rotation at 1 rad/s)."""
    dist, angle = step_cost(a, b)
    return dist / TRANSLATION_SPEED + angle / ROTATION_SPEED


def ring_candidates(
    box: Box3D, space: FreeSpace | None = None, *, azimuths: int = 16, elevations_deg: tuple[float, ...] = (30.0,),
    radius_scales: tuple[float, ...] = (1.0, 0.7),
) -> list[Pose]:
    """Candidate poses on rings around ``box``'s centre looking at it, kept only in free space.

    Radii: the paper's ring radius max(diagonal / 2, 1.5 m) times each of ``radius_scales``.
    """
    c = np.asarray(box.center, float)
    r0 = ring_radius(float(np.linalg.norm(box.size)))
    out = []
    for scale in radius_scales:
        for el in elevations_deg:
            e = math.radians(el)
            for i in range(azimuths):
                th = 2 * math.pi * i / azimuths
                eye = c + r0 * scale * np.array([math.cos(th) * math.cos(e), math.sin(th) * math.cos(e), math.sin(e)])
                if space is None or space.is_free(eye[:2]):
                    out.append(look_at(eye, c))
    return out


def select_views(
    surface: Surface, seen: np.ndarray, candidates: list[Pose], intrinsics: Intrinsics, start: Pose, *,
    max_views: int = 3, target: float = 0.9, min_gain: float = 0.05, seconds_per_share: float = 40.0,
) -> tuple[list[Pose], float]:
    """Greedy views by coverage gained per motion: (chosen poses in visiting order, final coverage).

    ``seen``: (N,) bool samples already covered. The score of a candidate is its
    new covered share minus its motion from the previous pose divided by
    ``seconds_per_share`` (seconds of motion worth the whole surface).
    """
    seen = np.asarray(seen, bool).copy()
    cover = [covered(surface, p, intrinsics) for p in candidates]
    chosen: list[Pose] = []
    here = start
    while len(chosen) < max_views and float(surface.weights[seen].sum()) < target:
        best, best_score, best_gain = -1, -np.inf, 0.0
        for i, c in enumerate(cover):
            gain = float(surface.weights[c & ~seen].sum())
            if gain < min_gain:
                continue
            score = gain - motion_seconds(here, candidates[i]) / seconds_per_share
            if score > best_score:
                best, best_score, best_gain = i, score, gain
        if best < 0 or best_gain < min_gain:
            break
        chosen.append(candidates[best])
        seen |= cover[best]
        here = candidates[best]
    return chosen, float(surface.weights[seen].sum())


def path_seconds(start: Pose, poses: list[Pose]) -> float:
    """Motion seconds of visiting ``poses`` in order from ``start``."""
    total, here = 0.0, start
    for p in poses:
        total += motion_seconds(here, p)
        here = p
    return total


def order_poses(start: Pose, poses: list[Pose]) -> list[Pose]:
    """``poses`` in an order of least motion from ``start`` (nearest neighbour + 2-opt; open path)."""
    if len(poses) < 2:
        return list(poses)
    left = list(range(len(poses)))
    order: list[int] = []
    here = start
    while left:
        j = min(left, key=lambda i: motion_seconds(here, poses[i]))
        order.append(j)
        left.remove(j)
        here = poses[j]
    best = [poses[i] for i in order]
    best_s = path_seconds(start, best)
    improved = True
    while improved:
        improved = False
        for i in range(len(best) - 1):
            for k in range(i + 1, len(best)):
                cand = best[:i] + best[i:k + 1][::-1] + best[k + 1:]
                s = path_seconds(start, cand)
                if s < best_s - 1e-9:
                    best, best_s, improved = cand, s, True
    return best
