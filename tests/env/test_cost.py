from __future__ import annotations

import math

import numpy as np
import pytest

from cgb.env.cost import CostMeter, rotation_between, trajectory_cost
from cgb.geometry import Pose, pose_from_yaw_pitch, rot_z, rotation_angle

START = pose_from_yaw_pitch((0, 0, 1.4), math.pi / 2)


def test_translation_ignores_height_change():
    # 3-4-5 triangle in x-y, plus 2 m of climbing that must not count.
    a = pose_from_yaw_pitch((3, 4, 3.4), math.pi / 2)
    c = trajectory_cost(START, [a])
    assert c.actions == 1
    assert c.trans_s == pytest.approx(5.0 / 0.5)
    assert c.rot_s == pytest.approx(0.0, abs=1e-12)
    assert c.total_s == pytest.approx(10.0)
    # The authors' 3D variant counts it.
    c3 = trajectory_cost(START, [a], horizontal=False)
    assert c3.trans_s == pytest.approx(math.sqrt(25 + 4) / 0.5)


def test_pure_rotation_sums_steps():
    views = [START.yawed(math.radians(20) * (i + 1)) for i in range(18)]
    c = trajectory_cost(START, views)
    assert c.actions == 18
    assert c.trans_s == pytest.approx(0.0, abs=1e-12)
    assert c.rot_s == pytest.approx(2 * math.pi)  # 18 x 20 deg, one second per radian


def test_observing_at_start_is_free_but_counts_an_action():
    c = trajectory_cost(START, [START, START])
    assert c.actions == 2 and c.total_s == pytest.approx(0.0, abs=1e-12)


def test_half_turns():
    back = START.yawed(math.pi)
    assert trajectory_cost(START, [back]).rot_s == pytest.approx(math.pi)
    # Two half turns in the same direction: 2 pi in total, not 0.
    assert trajectory_cost(START, [back, START]).rot_s == pytest.approx(2 * math.pi)
    # Pitch flip by 180 deg about the camera x axis.
    flip = Pose.from_rt(START.rotation @ np.diag([1.0, -1.0, -1.0]), START.position)
    assert trajectory_cost(START, [flip]).rot_s == pytest.approx(math.pi)


def test_near_identity_is_accurate_and_finite():
    for eps in (1e-9, 1e-7, 1e-5):
        r = rot_z(eps)
        assert rotation_between(np.eye(3), r) == pytest.approx(eps, rel=1e-6)
    # Rounding that would push the trace beyond 3 must not give NaN.
    r = np.eye(3) * (1 + 1e-15)
    assert rotation_between(np.eye(3), r) == pytest.approx(0.0, abs=1e-12)


def test_matches_the_trace_formula():
    rng = np.random.default_rng(0)
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        w, x, y, z = q
        r = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
        pa = START
        pb = Pose.from_rt(r, (1, 2, 3))
        assert rotation_between(pa.rotation, pb.rotation) == pytest.approx(rotation_angle(pa, pb), abs=1e-7)


def test_meter_step_and_total():
    m = CostMeter(START)
    step = m.add(START.translated_local((0, 0, 1.0)))  # 1 m forward, horizontal
    assert step.trans_s == pytest.approx(2.0)
    m.add(START.translated_local((0, 0, 1.0)).yawed(math.pi / 2))
    assert m.cost.actions == 2
    assert m.cost.trans_s == pytest.approx(2.0)
    assert m.cost.rot_s == pytest.approx(math.pi / 2)
    assert m.distance_m == pytest.approx(1.0)
