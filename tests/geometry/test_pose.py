from __future__ import annotations

import math

import numpy as np
import pytest

from cgb.geometry import (
    Pose,
    PoseError,
    look_at,
    pose_from_yaw_pitch,
    rot_x,
    rot_y,
    rot_z,
    rotation_angle,
)


def random_pose(rng: np.random.Generator) -> Pose:
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    return Pose.from_rt(q, rng.normal(size=3))


def test_matrix_round_trip_and_inverse():
    rng = np.random.default_rng(0)
    for _ in range(10):
        p = random_pose(rng)
        assert Pose.from_matrix(p.matrix).allclose(p)
        assert (p @ p.inverse()).allclose(Pose.identity(), atol=1e-9)
        assert (p.inverse() @ p).allclose(Pose.identity(), atol=1e-9)
        assert np.allclose(p.inverse().matrix, np.linalg.inv(p.matrix))


def test_composition_matches_matrix_product_and_points():
    rng = np.random.default_rng(1)
    a, b = random_pose(rng), random_pose(rng)
    pts = rng.normal(size=(5, 3))
    assert np.allclose((a @ b).matrix, a.matrix @ b.matrix)
    assert np.allclose((a @ b).transform_points(pts), a.transform_points(b.transform_points(pts)))
    assert np.allclose(a.inverse().transform_points(a.transform_points(pts)), pts)


def test_matrix_is_a_copy_and_pose_is_frozen():
    p = Pose.identity()
    m = p.matrix
    m[0, 3] = 5
    assert p.position[0] == 0
    with pytest.raises(AttributeError):
        p._m = np.eye(4)  # type: ignore[misc]


@pytest.mark.parametrize("bad", [np.eye(3), np.full((4, 4), np.nan), np.diag([1, 1, -1, 1.0]),
                                 np.diag([2, 1, 1, 1.0]), np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1.0]])])
def test_invalid_matrices_raise(bad):
    with pytest.raises(PoseError):
        Pose.from_matrix(bad)


def test_rotation_angle_hand_cases():
    i = Pose.identity()
    assert rotation_angle(i, i) == pytest.approx(0.0)
    for ang in (0.1, 1.0, math.pi / 2, 2.5):
        for rot in (rot_x, rot_y, rot_z):
            assert rotation_angle(i, Pose.from_rt(rot(ang), [1, 2, 3])) == pytest.approx(ang, abs=1e-7)
    # 180 degrees: trace = -1 exactly.
    assert rotation_angle(i, Pose.from_rt(rot_z(math.pi), [0, 0, 0])) == pytest.approx(math.pi, abs=1e-6)
    # Near identity: trace argument slightly above 1 must be clipped, not NaN.
    tiny = rotation_angle(i, Pose.from_rt(rot_z(1e-9), [0, 0, 0]))
    assert 0.0 <= tiny < 1e-6
    # Symmetric and position-independent.
    a, b = Pose.from_rt(rot_x(0.3), [0, 0, 0]), Pose.from_rt(rot_y(0.7) @ rot_x(0.3), [5, 5, 5])
    assert rotation_angle(a, b) == pytest.approx(rotation_angle(b, a))
    assert rotation_angle(a, b) == pytest.approx(0.7, abs=1e-9)
    # Plain 4x4 arrays are accepted.
    assert rotation_angle(np.eye(4), Pose.from_rt(rot_z(0.4), [0, 0, 0]).matrix) == pytest.approx(0.4)


def test_start_pose_convention():
    p = pose_from_yaw_pitch([0, 0, 1.4], math.pi / 2)
    assert np.allclose(p.forward, [0, 1, 0])
    assert np.allclose(p.rotation[:, 0], [1, 0, 0])  # camera x = world +x
    assert np.allclose(p.rotation[:, 1], [0, 0, -1])  # camera y (down) = world -z
    assert p.yaw == pytest.approx(math.pi / 2)
    assert p.pitch == pytest.approx(0.0)


def test_yawed_and_pitched():
    p = pose_from_yaw_pitch([1, 2, 1.4], math.pi / 2)
    y = p.yawed(math.radians(30))
    assert y.yaw == pytest.approx(math.radians(120))
    assert np.allclose(y.position, p.position)
    assert rotation_angle(p, y) == pytest.approx(math.radians(30))
    up = p.pitched(math.radians(20))
    assert up.pitch == pytest.approx(math.radians(20))  # positive looks up
    assert up.forward[2] > 0
    assert up.yaw == pytest.approx(p.yaw)
    down = p.pitched(math.radians(-20)).yawed(math.radians(18))
    assert down.pitch == pytest.approx(math.radians(-20))
    assert down.yaw == pytest.approx(math.radians(108))
    # Matches the explicit construction.
    assert down.allclose(pose_from_yaw_pitch([1, 2, 1.4], math.radians(108), math.radians(-20)), atol=1e-9)


def test_yaw_when_looking_straight_down_or_up():
    for yaw in (0.5, -2.0):
        down = pose_from_yaw_pitch([0, 0, 0], yaw, -math.pi / 2)
        up = pose_from_yaw_pitch([0, 0, 0], yaw, math.pi / 2)
        assert down.yaw == pytest.approx(yaw)
        assert up.yaw == pytest.approx(yaw)


def test_translated_local_and_moved_to():
    p = pose_from_yaw_pitch([0, 0, 1], 0.0)
    back = p.translated_local([0, 0, -0.45])
    assert np.allclose(back.position, [-0.45, 0, 1])
    assert np.allclose(p.moved_to([3, 3, 3]).position, [3, 3, 3])
    assert rotation_angle(p, p.moved_to([3, 3, 3])) == pytest.approx(0)


def test_look_at():
    p = look_at([0, 0, 1], [2, 0, 1])
    assert np.allclose(p.forward, [1, 0, 0])
    assert np.allclose(p.rotation[:, 1], [0, 0, -1])  # upright: image down = world down
    q = look_at([1, 1, 2], [0, 0, 0])
    f = -np.array([1, 1, 2]) / math.sqrt(6)
    assert np.allclose(q.forward, f)
    assert abs(q.rotation[2, 0]) < 1e-9  # no roll: camera x horizontal
    # Straight down still gives a valid pose.
    assert np.allclose(look_at([0, 0, 2], [0, 0, 0]).forward, [0, 0, -1])
    with pytest.raises(PoseError):
        look_at([1, 1, 1], [1, 1, 1])
