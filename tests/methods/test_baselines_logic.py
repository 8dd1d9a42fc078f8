"""Baselines' exploration and cost accounting with scripted perception (rendering-free)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cgb.geometry import pose_from_yaw_pitch
from cgb.methods.baselines import (
    CentralRotationGrounding,
    MemoryOnlyGrounding,
    WanderingGrounding,
    central_rotation_poses,
    wandering_route,
)
from cgb.methods.crop3d import merge_instances, relation_from_phrase
from tests.methods.fakes import FakeEnv, ScriptedVLM, base_script, perception


def test_wandering_route_starts_nearest_and_wraps():
    start = pose_from_yaw_pitch((0, 0, 1.4), 0, 0)
    seq = [pose_from_yaw_pitch((x, 0, 1.4), 0, 0) for x in (3.0, 2.0, 0.1, 1.0, 4.0)]
    route = wandering_route(start, seq)
    assert [p.position[0] for p in route] == [0.1, 1.0, 4.0, 3.0, 2.0]
    assert wandering_route(start, []) == []


def test_central_rotation_is_a_full_turn_in_place():
    start = pose_from_yaw_pitch((0, 0, 1.4), math.pi / 2, 0)
    poses = central_rotation_poses(start)
    assert len(poses) == 18
    yaws = sorted(round(math.degrees((p.yaw - start.yaw) % (2 * math.pi)), 6) % 360 for p in poses)
    assert yaws == pytest.approx([20.0 * i for i in range(18)])


@pytest.mark.parametrize(
    "cls,actions,zero_trans",
    [(CentralRotationGrounding, 18, True), (MemoryOnlyGrounding, 0, True), (WanderingGrounding, 6, False)],
)
def test_baseline_cost_accounting(cls, actions, zero_trans):
    env = FakeEnv(n_memory=6)
    pred = cls(perception(ScriptedVLM(base_script()))).run(env)
    assert pred.box is not None
    assert env.cost.actions == actions
    assert (env.cost.trans_s == 0) == zero_trans
    if cls is MemoryOnlyGrounding:
        assert env.cost.total_s == 0
    if cls is CentralRotationGrounding:
        assert env.cost.rot_s > 0


def test_grounder_re_asks_with_feedback_on_invalid_ids():
    script = base_script()
    calls = {"n": 0}

    def select(q):
        calls["n"] += 1
        if q.feedback is None:
            return {"valid": False, "error": "id 999 was not shown"}
        return {"image_id": q.image_ids[0]}

    script["image_selection"] = select
    env = FakeEnv()
    pred = MemoryOnlyGrounding(perception(ScriptedVLM(script))).run(env)
    assert calls["n"] == 2 and pred.box is not None


def test_unknown_option_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown method options"):
        CentralRotationGrounding(perception(ScriptedVLM(base_script())), bogus=1)


@pytest.mark.parametrize(
    "phrase,rel",
    [("on top of", "supported_by"), ("closest to", "closest"), ("farthest from", "farthest"),
     ("between", "between"), ("under", "below"), ("beneath", "below"), ("over", "above"), ("blah", None)],
)
def test_relation_from_phrase(phrase, rel):
    assert relation_from_phrase(phrase) == rel


def test_merge_instances_joins_views_of_one_object():
    rng = np.random.default_rng(0)
    a1 = rng.normal([0, 0, 0.5], 0.05, (50, 3))
    a2 = rng.normal([0.05, 0, 0.5], 0.05, (50, 3))
    b = rng.normal([2, 0, 0.5], 0.05, (50, 3))
    merged = merge_instances([a1, b, a2])
    assert len(merged) == 2
    assert sorted(len(m) for m in merged) == [50, 100]
