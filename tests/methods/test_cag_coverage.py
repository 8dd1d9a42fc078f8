"""CAG's view selection by coverage and its view ordering, on constructed boxes and cameras."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cgb.frame import Frame
from cgb.geometry import Box3D, Intrinsics, look_at, pose_from_yaw_pitch
from cgb.methods.cag.coverage import (
    box_surface,
    coverage_of,
    covered,
    motion_seconds,
    order_poses,
    path_seconds,
    ring_candidates,
    select_views,
)
from cgb.methods.space import FreeSpace

K = Intrinsics(64, 48, 50.0, 50.0, 31.5, 23.5)
BOX = Box3D([0.0, 0.0, 0.5], [0.4, 0.4, 0.4])


def view_from(azimuth_deg: float, radius: float = 2.0, height: float = 1.4):
    a = math.radians(azimuth_deg)
    return look_at([radius * math.cos(a), radius * math.sin(a), height], BOX.center)


def faces_seen(surface, seen):
    """Which faces (by normal) have any covered sample."""
    return {tuple(int(v) for v in n) for n in np.unique(surface.normals[seen], axis=0)}


def test_surface_has_five_faces_no_bottom_and_area_weights():
    s = box_surface(Box3D([0, 0, 0], [1.0, 2.0, 0.5]), per_face=4)
    assert len(s.points) == 5 * 16
    assert s.weights.sum() == pytest.approx(1.0)
    assert not np.any(s.normals[:, 2] < 0)
    top = s.normals[:, 2] > 0
    assert s.weights[top].sum() == pytest.approx(2.0 / (2 * (1 * 0.5 + 2 * 0.5) + 2.0))
    # every sample sits just outside the box on its face
    assert np.all(np.abs(s.points).max(axis=0) > np.array([0.5, 1.0, 0.25]) - 1e-9)


def test_a_view_from_the_front_and_above_covers_front_and_top_only():
    s = box_surface(BOX)
    seen = covered(s, view_from(0.0), K)  # camera on +x, above the box
    assert faces_seen(s, seen) == {(1, 0, 0), (0, 0, 1)}


def test_occlusion_in_a_taken_frames_depth_hides_faces():
    s = box_surface(BOX)
    pose = view_from(0.0)
    near = Frame(np.zeros((48, 64, 3), np.uint8), np.full((48, 64), 0.5, np.float32), pose, K)
    far = Frame(np.zeros((48, 64, 3), np.uint8), np.full((48, 64), 9.0, np.float32), pose, K)
    assert not coverage_of(s, [near]).any()  # a surface 0.5 m in front of the camera hides everything
    assert coverage_of(s, [far]).sum() == covered(s, pose, K).sum()


def test_select_views_adds_the_unseen_back_first_and_stops_at_the_target():
    s = box_surface(BOX)
    start = view_from(0.0)
    seen = covered(s, start, K)
    cands = [view_from(a) for a in range(0, 360, 30)]
    chosen, final = select_views(s, seen, cands, K, start, max_views=3, target=0.99)
    assert chosen and 1 <= len(chosen) <= 3
    first = chosen[0].position
    assert first[0] < 0  # the far side (-x), where the unseen faces are
    assert final > float(s.weights[seen].sum())
    # already covered: nothing to add
    none, _ = select_views(s, np.ones(len(s.points), bool), cands, K, start)
    assert none == []
    # a modest target stops after one view
    one, cov = select_views(s, seen, cands, K, start, max_views=3, target=0.5)
    assert len(one) == 1 and cov >= 0.5


def test_select_views_prefers_the_nearer_of_two_equal_views():
    s = box_surface(Box3D([0.0, 0.0, 0.5], [0.4, 0.4, 0.4]))
    start = view_from(0.0)
    seen = covered(s, start, K)
    near, far = view_from(90.0, radius=2.0), view_from(270.0, radius=2.0)
    start_near = pose_from_yaw_pitch([0.0, 2.5, 1.4], 0.0)  # the robot stands near the +y view
    chosen, _ = select_views(s, seen, [far, near], K, start_near, max_views=1)
    assert chosen and chosen[0] is near


def test_order_poses_never_costs_more_than_the_given_order():
    rng = np.random.default_rng(0)
    start = pose_from_yaw_pitch([0, 0, 1.4], 0.0)
    poses = [view_from(float(a)) for a in rng.permutation(np.arange(0, 360, 30))]
    ordered = order_poses(start, poses)
    assert sorted(map(id, ordered)) == sorted(map(id, poses))
    assert path_seconds(start, ordered) <= path_seconds(start, poses) + 1e-9
    ring = [view_from(float(a)) for a in range(0, 360, 30)]
    assert path_seconds(start, ordered) <= path_seconds(start, ring) + 1e-6  # as good as walking round


def test_order_poses_on_a_line_walks_it_from_the_nearer_end():
    start = pose_from_yaw_pitch([0, 0, 1.4], 0.0)
    line = [pose_from_yaw_pitch([x, 0, 1.4], 0.0) for x in (3.0, 1.0, 2.0, 4.0)]
    xs = [p.position[0] for p in order_poses(start, line)]
    assert xs == [1.0, 2.0, 3.0, 4.0]
    assert motion_seconds(start, line[1]) == pytest.approx(2.0)  # 1 m at 0.5 m/s, no turn


def test_ring_candidates_keep_only_free_positions():
    free = FreeSpace(np.array([-5.0, -5.0]), np.array([5.0, 5.0]), np.zeros((50, 50), bool), 0.2)
    half = FreeSpace(np.array([0.0, -5.0]), np.array([5.0, 5.0]), np.zeros((25, 50), bool), 0.2)
    all_c = ring_candidates(BOX, free)
    some = ring_candidates(BOX, half)
    assert len(all_c) == 32 and 0 < len(some) < len(all_c)
    assert all(p.position[0] >= 0 for p in some)
    for p in all_c:  # each looks at the box centre
        d = BOX.center - p.position
        assert np.dot(p.forward, d / np.linalg.norm(d)) == pytest.approx(1.0)
