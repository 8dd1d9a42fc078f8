"""Each path of MCG's memory retrieval and grounding, driven by scripted answers."""

from __future__ import annotations

import pytest

from cgb.methods.mcg.agent import MemChangingGrounder
from cgb.methods.policies import sras_vertical_poses
from cgb.methods.space import FreeSpace
from tests.methods.fakes import FakeEnv, ScriptedVLM, base_script, perception


def _events(pred, module):
    return [e for e in pred.trace.events if e["module"] == module]


def _purposes(pred):
    return [(e["purpose"], e["count"]) for e in _events(pred, "observe")]


def _ring(pred):
    return sum(c for p, c in _purposes(pred) if p == "ring")


def _run(script, **options):
    vlm = ScriptedVLM(script)
    env = FakeEnv()
    pred = MemChangingGrounder(perception(vlm), **options).run(env)
    return pred, env, vlm


def test_verifiable_both_stayed_outputs_the_revisited_target_view():
    pred, env, vlm = _run(base_script())
    assert pred.box is not None
    assert _purposes(pred)[:2] == [("revisit_target", 1), ("revisit_anchor", 1)]
    assert _events(pred, "retrieval_outcome")[0]["outcome"] == "both_stayed"
    assert _events(pred, "target_image")[0]["frame"] == "cur/0"  # the revisited target view
    assert "sras_target_choice" not in vlm.kinds() and "oss_selection" not in vlm.kinds()
    ring = _ring(pred)
    assert 0 < ring <= 16  # ring poses outside the remembered room are dropped
    assert env.cost.actions == 2 + ring


def test_verifiable_target_moved_anchor_stayed_runs_sras_from_anchor():
    script = base_script(direction="up")
    script["compare"] = lambda q: {"same_position": q.object_class == "table"}
    pred, env, vlm = _run(script)
    assert _events(pred, "retrieval_outcome")[0]["outcome"] == "anchor_stayed"
    assert ("sras", 20) in _purposes(pred)
    sras = _events(pred, "sras")[0]
    assert sras["direction"] == "up" and sras["frame"] is not None
    # SRAS views start from the anchor's memory pose, backed off (and kept in the remembered room)
    anchor_mem = env.memory[2]
    expected = sras_vertical_poses(anchor_mem.pose, "up", FreeSpace.from_frames(env.memory))
    assert env.observations[2].pose.allclose(expected[0])


def test_verifiable_anchor_moved_oss_for_anchor_with_early_stop_then_sras():
    script = base_script()
    script["compare"] = lambda q: {"same_position": False}
    seen = {"n": 0}

    def oss(q):  # the anchor shows up in the 7th OSS view
        seen["n"] += 1
        if len(q.image_ids) > 6:
            return {"image_id": q.image_ids[6], "found": True}
        return {"image_id": None, "found": False}

    script["oss_selection"] = oss
    pred, env, vlm = _run(script)
    assert _events(pred, "retrieval_outcome")[0]["outcome"] == "anchor_moved"
    oss_obs = [c for p, c in _purposes(pred) if p == "oss_anchor"]
    assert oss_obs == [5, 5]  # stopped after the second batch of five
    assert seen["n"] == 2
    assert ("sras", 20) in _purposes(pred)


def test_unverifiable_anchor_stayed_uses_sras_horizontal():
    script = base_script(relation="closest to", verifiable=False, direction="near")
    pred, env, vlm = _run(script)
    assert _purposes(pred)[0] == ("revisit_anchor", 1)
    assert ("sras", 20) in _purposes(pred)
    assert "memory_retrieval_unverifiable" in vlm.kinds()


def test_unverifiable_anchor_moved_oss_at_centre_for_target():
    script = base_script(relation="farthest from", verifiable=False, direction="far")
    script["compare"] = lambda q: {"same_position": False}
    pred, env, vlm = _run(script)
    assert ("oss_target", 20) in _purposes(pred)
    assert not any(p == "sras" for p, _ in _purposes(pred))


def test_nothing_found_falls_back_to_oss_at_clearest_target_class_image():
    script = base_script(relation="closest to", verifiable=False)
    script["compare"] = lambda q: {"same_position": True}
    script["sras_target_choice"] = lambda q: {"image_id": None, "found": False}
    pred, env, vlm = _run(script)
    fb = _events(pred, "fallback")
    assert fb and fb[0]["frame"] is not None
    assert ("fallback", 20) in _purposes(pred)
    # the fallback OSS stands where the clearest target-class memory image was taken
    clear = env.memory[fb[0]["memory_frame"]]
    fallback_obs = env.observations[1 + 20]
    assert fallback_obs.pose.position == pytest.approx(clear.pose.position, abs=1e-6)
    assert pred.box is not None


def test_without_fallback_no_target_means_no_box():
    script = base_script(relation="closest to", verifiable=False)
    script["sras_target_choice"] = lambda q: {"image_id": None, "found": False}
    pred, env, vlm = _run(script, use_fallback=False)
    assert pred.box is None
    assert not _events(pred, "fallback")


@pytest.mark.parametrize("mode,ring", [("single", False), ("ring", True), ("ring+filter", True)])
def test_projection_modes(mode, ring):
    pred, env, vlm = _run(base_script(), projection=mode)
    assert pred.box is not None
    assert (_ring(pred) > 0) == ring
    assert ("good_views" in vlm.kinds()) == (mode == "ring+filter")


def test_no_memory_observes_the_wandering_route_instead():
    pred, env, vlm = _run(base_script(), use_memory=False, no_memory_stride=1)
    assert _purposes(pred)[0] == ("no_memory", 6)
    assert pred.box is not None


def test_bad_projection_option_is_rejected():
    with pytest.raises(ValueError, match="projection"):
        MemChangingGrounder(perception(ScriptedVLM(base_script())), projection="nope")


class TwoBoxDetector:
    """Two boxes per frame, so the VLM is asked to choose."""

    name = "two"

    def detect(self, frame, phrases):
        from cgb.perception.detections import Detections2D

        return Detections2D([[4, 16, 20, 32], [40, 16, 56, 32]], [0.9, 0.8], [phrases[0]] * 2)


@pytest.mark.parametrize("verifiable", [True, False])
def test_box_choice_gets_the_description_of_the_step_that_chose_the_image(verifiable):
    said = "The cup is in the middle right of image 3, centred at 75% of the width and 50% of the height."
    script = base_script(relation="on" if verifiable else "closest to", verifiable=verifiable)
    script["sras_target_choice"] = lambda q: {"image_id": q.image_ids[0], "found": True, "description": said}
    script["memory_retrieval_verifiable"] = lambda q: {
        "found": True, "target_image_id": q.image_ids[1], "anchor_image_id": q.image_ids[2],
        "target_class_image_id": q.image_ids[-1], "description": said}
    vlm = ScriptedVLM(script)
    from cgb.perception.base import Perception
    from tests.methods.fakes import BoxSegmenter

    pred = MemChangingGrounder(Perception(vlm, TwoBoxDetector(), BoxSegmenter())).run(FakeEnv())
    asked = [q for q in vlm.asked if q.kind == "box_choice"]
    assert asked and asked[0].description == said
    assert pred.box is not None


def test_fallback_box_choice_gets_no_stale_description():
    script = base_script(relation="closest to", verifiable=False)
    script["sras_target_choice"] = lambda q: {"image_id": None, "found": False, "description": "stale"}
    vlm = ScriptedVLM(script)
    from cgb.perception.base import Perception
    from tests.methods.fakes import BoxSegmenter

    MemChangingGrounder(Perception(vlm, TwoBoxDetector(), BoxSegmenter())).run(FakeEnv())
    asked = [q for q in vlm.asked if q.kind == "box_choice"]
    assert asked and asked[0].description == ""


def test_paper_ring_keeps_all_sixteen_poses_free_space_ring_drops_some():
    free, _, _ = _run(base_script())
    paper, env, _ = _run(base_script(), ring="paper")
    assert _ring(paper) == 16 and _ring(free) < 16
    assert paper.trace is not None and "ring-paper" in MemChangingGrounder(
        perception(ScriptedVLM(base_script())), ring="paper").name


def test_bad_ring_option_is_rejected():
    with pytest.raises(ValueError, match="ring"):
        MemChangingGrounder(perception(ScriptedVLM(base_script())), ring="round")
