"""CAG's change detection on constructed RGB-D frames: a wall, and an object patch in front of it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cgb.frame import Frame
from cgb.geometry import Intrinsics, pose_from_yaw_pitch
from cgb.methods.cag.change import (
    CHANGED,
    OCCLUDED,
    UNCHANGED,
    UNSEEN,
    compare_depth,
    new_surface_share,
)
from cgb.methods.cag.tolerance import Tolerance

K = Intrinsics(64, 48, 50.0, 50.0, 31.5, 23.5)
POSE = pose_from_yaw_pitch((0.0, 0.0, 1.0), math.pi / 2, 0.0)  # looking along +y
WALL, OBJ = 3.0, 2.0


def scene(patch=(slice(16, 32), slice(24, 40)), depth=OBJ, colour=(200, 30, 30), occluder=None, k=K, pose=POSE):
    """A wall at 3 m; an object patch (rows, cols at 64x48) at ``depth``; optionally a nearer occluder."""
    sy, sx = k.height / 48, k.width / 64
    d = np.full((k.height, k.width), WALL, np.float32)
    rgb = np.full((k.height, k.width, 3), 120, np.uint8)

    def scaled(p):
        return slice(int(p[0].start * sy), int(p[0].stop * sy)), slice(int(p[1].start * sx), int(p[1].stop * sx))

    if patch is not None:
        d[scaled(patch)] = depth
        rgb[scaled(patch)] = colour
    if occluder is not None:
        d[scaled(occluder)] = 1.0
        rgb[scaled(occluder)] = (10, 200, 10)
    return Frame(rgb, d, pose, k, None, 0, "s")


def object_points(frame, patch=(slice(16, 32), slice(24, 40))):
    mask = np.zeros(frame.shape, bool)
    mask[patch] = True
    return frame.intrinsics.backproject(frame.depth, frame.pose, mask)


def test_same_scene_is_unchanged():
    before = scene()
    check = compare_depth(object_points(before), before, scene())
    assert check.verdict == UNCHANGED and check.agree == pytest.approx(1.0) and check.points > 100


def test_removed_object_shows_the_wall_behind_it():
    before = scene()
    check = compare_depth(object_points(before), before, scene(patch=None))
    assert check.verdict == CHANGED and check.farther == pytest.approx(1.0)


def test_moved_object_is_changed():
    before = scene()
    after = scene(patch=(slice(16, 32), slice(44, 60)))  # slid to the right by 20 px
    check = compare_depth(object_points(before), before, after)
    assert check.verdict == CHANGED and check.agree < 0.1


def test_something_in_front_is_occluded_not_changed():
    before = scene()
    after = scene(occluder=(slice(10, 40), slice(20, 44)))
    check = compare_depth(object_points(before), before, after)
    assert check.verdict == OCCLUDED and check.nearer == pytest.approx(1.0)


def test_object_outside_todays_view_is_unseen():
    before = scene()
    after = scene(pose=POSE.yawed(math.pi))  # turned around
    assert compare_depth(object_points(before), before, after).verdict == UNSEEN


def test_points_memory_did_not_see_from_that_pose_are_not_tested():
    """Back-side points of the remembered cloud (hidden from the memory pose) do not count as 'nearer'."""
    before = scene()
    front = object_points(before)
    back = front + np.array([0.0, 0.3, 0.0], np.float32)  # 30 cm further along the view: hidden
    check = compare_depth(np.concatenate([front, back]), before, scene())
    assert check.verdict == UNCHANGED and check.points == len(front)


def test_flat_object_slid_at_the_same_depth_is_caught_by_colour():
    before = scene(depth=WALL - 0.01)  # a 1 cm sheet on the wall
    after = scene(patch=(slice(16, 32), slice(44, 60)), depth=WALL - 0.01)
    pts = object_points(before)
    assert compare_depth(pts, before, after).verdict == CHANGED
    assert compare_depth(pts, before, after, Tolerance(colour=0)).verdict == UNCHANGED  # depth alone cannot tell


def test_todays_camera_may_have_another_resolution():
    before = scene()
    after = scene(k=K.scaled(32, 24))
    assert compare_depth(object_points(before), before, after).verdict == UNCHANGED
    after_gone = scene(patch=None, k=K.scaled(32, 24))
    assert compare_depth(object_points(before), before, after_gone).verdict == CHANGED


def test_new_surface_share_tells_a_newcomer_from_a_resident():
    memory_empty, memory_full, today = scene(patch=None), scene(), scene()
    pts = object_points(today)
    assert new_surface_share(pts, today, memory_empty) == pytest.approx(1.0)
    assert new_surface_share(pts, today, memory_full) == pytest.approx(0.0)
    assert new_surface_share(np.zeros((0, 3)), today, memory_full) == 0.0
