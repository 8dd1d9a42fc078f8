from __future__ import annotations

import math

import numpy as np
import pytest

from cgb.geometry import pose_from_yaw_pitch, rotation_angle
from cgb.methods import policies as pol
from cgb.methods.space import FreeSpace


def _space() -> FreeSpace:
    occ = np.zeros((20, 20), bool)
    occ[14:16, 14:16] = True  # a piece of furniture at x, y in [0.8, 1.2)
    return FreeSpace(np.array([-2.0, -2.0]), np.array([2.0, 2.0]), occ, 0.2)


START = pose_from_yaw_pitch((0.0, 0.0, 1.4), math.pi / 2, 0.0)


def test_oss_twenty_views_18_deg_apart_pitched_down():
    poses = pol.oss_poses(START)
    assert len(poses) == 20
    for i, p in enumerate(poses):
        assert p.pitch == pytest.approx(math.radians(-20))
        dyaw = (p.yaw - START.yaw) % (2 * math.pi)
        assert dyaw == pytest.approx(math.radians(18 * i) % (2 * math.pi), abs=1e-9)
        assert np.allclose(p.position, START.position)
    # a turn about the gravity axis: consecutive views are 18 deg apart whatever the pitch
    assert math.degrees(rotation_angle(poses[0], poses[1])) == pytest.approx(18.0)


@pytest.mark.parametrize("direction,sign", [("up", 1), ("down", -1)])
def test_sras_vertical_back_off_and_sweep(direction, sign):
    anchor = pose_from_yaw_pitch((0.0, 0.0, 1.4), 0.0, math.radians(-10))
    poses = pol.sras_vertical_poses(anchor, direction)
    assert len(poses) == 20
    # backed off 0.45 m along the optical axis
    back = anchor.position - 0.45 * anchor.forward
    for p in poses:
        assert np.allclose(p.position, back, atol=1e-9)
    yaws = sorted({round(math.degrees(p.yaw), 6) for p in poses})
    assert yaws == [-90.0, -45.0, 0.0, 45.0, 90.0]
    pitches = sorted({round(math.degrees(p.pitch), 6) for p in poses})
    expected = sorted(round(-10 + sign * d, 6) for d in (0, 18, 36, 54))
    assert pitches == expected


def test_sras_horizontal_moves_toward_centre():
    anchor = pose_from_yaw_pitch((1.0, 1.0, 1.4), 0.0, math.radians(-20))
    poses = pol.sras_horizontal_poses(anchor, np.array([0.0, 0.0]))
    assert len(poses) == 20
    back = anchor.position - 0.15 * anchor.forward
    expect_xy = back[:2] + 0.2 * (np.zeros(2) - back[:2])
    for p in poses:
        assert np.allclose(p.position[:2], expect_xy)
        assert p.pitch == pytest.approx(math.radians(-25))
    assert pol.sras_poses(anchor, "between", np.zeros(2))[0].allclose(poses[0])
    with pytest.raises(ValueError):
        pol.sras_vertical_poses(anchor, "near")


def test_ring_radius_rule_and_look_at_centre():
    assert pol.ring_radius(1.0) == 1.5
    assert pol.ring_radius(4.0) == 2.0
    c = np.array([0.0, 0.0, 0.5])
    poses = pol.ring_poses(c, 1.0)
    assert len(poses) == 16
    for p in poses:
        v = c - p.position
        assert np.linalg.norm(v) == pytest.approx(1.5)
        assert np.allclose(p.forward, v / np.linalg.norm(v))
        assert math.degrees(math.asin(-v[2] / np.linalg.norm(v))) == pytest.approx(30)


def test_free_space_keeps_poses_inside_and_out_of_furniture():
    space = _space()
    assert space.is_free([0.0, 0.0])
    assert not space.is_free([1.0, 1.0])  # furniture
    assert not space.is_free([3.0, 0.0])  # outside the room
    moved = space.make_valid(np.array([3.0, 0.0, 1.4]))
    assert space.is_free(moved[:2]) and moved[2] == 1.4
    for p in pol.oss_poses(pose_from_yaw_pitch((3.5, 0.2, 1.4), 0, 0), space):
        assert space.is_free(p.position[:2])
    ring = pol.ring_poses(np.array([1.7, 0.0, 0.5]), 0.5, space)
    assert 0 < len(ring) <= 16
    assert all(space.is_free(p.position[:2]) for p in ring)
