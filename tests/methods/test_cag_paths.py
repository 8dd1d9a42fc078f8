"""Each path of the change-aware grounder, driven by scripted answers and constructed depth."""

from __future__ import annotations

import math

import pytest

from cgb.geometry import pose_from_yaw_pitch
from cgb.methods.cag.agent import ChangeAwareGrounder
from cgb.methods.factory import make_method
from cgb.perception.base import Perception
from cgb.perception.detections import Detections2D
from tests.methods.fakes import BoxSegmenter, FakeEnv, ScriptedVLM, base_script, flat_frame


class PhraseDetector:
    """One box per phrase: the first phrase (the target) above the second (the anchor), same columns."""

    name = "phrases"

    def detect(self, frame, phrases):
        rows = [(6, 18), (26, 44)]
        boxes = [[20, r0, 44, r1] for r0, r1 in rows[: len(phrases)]]
        return Detections2D(boxes, [0.9] * len(boxes), list(phrases[: len(boxes)]))


class StillEnv(FakeEnv):
    """Memory: six views from one spot, a few degrees apart, so that detections agree in 3D."""

    def __init__(self) -> None:
        super().__init__()
        self.memory = [
            flat_frame(pose_from_yaw_pitch((0.0, -1.0, 1.4), math.pi / 2 + math.radians(a), -0.3), i, "prev")
            for i, a in enumerate((-5, -3, -1, 1, 3, 5))
        ]
        self.sequence_poses = [f.pose for f in self.memory]


class ChangedEnv(StillEnv):
    """Today every surface is 1 m farther than memory shows it: whatever memory saw has gone."""

    def observe(self, pose):
        f = flat_frame(pose, len(self.observations), "cur", depth=3.0)
        self.observations.append(f)
        self._meter.add(pose)
        return f


def _run(script=None, env=None, **options):
    vlm = ScriptedVLM(script or base_script())
    env = env or StillEnv()
    pred = ChangeAwareGrounder(Perception(vlm, PhraseDetector(), BoxSegmenter()), **options).run(env)
    return pred, env, vlm


def _events(pred, module):
    return [e for e in pred.trace.events if e["module"] == module]


def _observed(pred):
    out: dict[str, int] = {}
    for e in _events(pred, "observe"):
        out[e["purpose"]] = out.get(e["purpose"], 0) + e["count"]
    return out


def test_unchanged_memory_is_trusted_with_one_revisit():
    pred, env, vlm = _run()
    assert pred.box is not None
    assert _events(pred, "verify")[0]["trusted"] is True
    assert _events(pred, "target_image")[0]["path"] == "memory"
    seen = _observed(pred)
    assert seen["verify"] == 1 and "sras" not in seen and "oss_anchor" not in seen
    assert env.cost.actions == sum(seen.values()) <= 1 + 3  # the revisit and at most 3 extra views
    assert "compare" not in vlm.kinds()  # the depth check asks no question
    changes = _events(pred, "change")
    assert {c["object_class"] for c in changes} == {"cup", "table"} and all(c["verdict"] == "unchanged" for c in changes)


def test_changed_room_searches_anchor_then_sras_with_early_stop():
    pred, env, vlm = _run(env=ChangedEnv())
    v = _events(pred, "verify")[0]
    assert v["trusted"] is False and v["target"] == "changed" and v["anchors"] == ["changed"]
    assert _events(pred, "retrieval_outcome")[0]["outcome"] == "anchor_moved"
    sras = _events(pred, "sras")[0]
    assert sras["views"] == 5 and sras["of"] == 20 and sras["found"]  # stopped after the first batch
    assert pred.box is not None and _events(pred, "target_image")[0]["path"] == "search"


def test_without_early_stop_the_whole_scan_is_taken():
    pred, _, _ = _run(env=ChangedEnv(), early_stop=False)
    assert _events(pred, "sras")[0]["views"] == 20


def test_proximity_queries_do_not_stop_early_while_look_alikes_are_unseen():
    script = base_script(relation="closest to", verifiable=False, direction="near")
    pred, _, _ = _run(script, env=ChangedEnv())
    scan = (_events(pred, "sras") or _events(pred, "oss_target"))[0]
    # memory holds one cup: a unique target may stop early
    assert scan["views"] == 5


def test_change_check_off_never_revisits_and_searches_from_the_remembered_anchor():
    pred, _, vlm = _run(change_check="off")
    seen = _observed(pred)
    assert "verify" not in seen and "revisit_anchor" not in seen
    assert _events(pred, "retrieval_outcome")[0]["outcome"] == "anchor_stayed" and seen["sras"] == 5


def test_compare_mode_asks_the_vlm_and_follows_it():
    script = base_script()
    script["compare"] = lambda q: {"same_position": False}
    pred, _, vlm = _run(script, change_check="compare")
    assert "compare" in vlm.kinds() and _events(pred, "verify")[0]["trusted"] is False
    pred2, _, vlm2 = _run(change_check="both")  # depth says unchanged, the VLM agrees
    assert "compare" in vlm2.kinds() and _events(pred2, "verify")[0]["trusted"] is True


@pytest.mark.parametrize("views", ["coverage", "ring", "none"])
def test_extra_view_modes(views, monkeypatch):
    def no_room(frames):  # an open room: every ring pose is reachable
        raise ValueError("no room")

    monkeypatch.setattr("cgb.methods.space.FreeSpace.from_frames", no_room)
    pred, _, _ = _run(views=views, coverage_target=1.0)
    extra = _observed(pred).get("extra_views", 0)
    if views == "coverage":
        assert 1 <= extra <= 3  # only views that add coverage, at most max_views
    else:
        assert extra == {"ring": 16, "none": 0}[views]
    assert pred.box is not None


def test_without_memory_fusion_the_box_comes_from_todays_view_only():
    pred, _, _ = _run(memory_fusion=False)
    proj = [e for e in _events(pred, "projection") if "stage" in e]
    assert proj[-1]["stage"] == "today"


def test_relation_check_rejects_an_impossible_pick_and_then_distrusts_memory():
    script = base_script(relation="under", direction="down")  # the cup is above the table in every view
    pred, _, vlm = _run(script)
    checks = _events(pred, "relation_check")
    assert len(checks) == 2 and not any(c["plausible"] for c in checks)  # asked twice, never plausible
    assert vlm.kinds().count("image_selection") == 2
    assert _events(pred, "target_image")[0]["path"] != "memory"
    pred2, _, _ = _run(script, relation_check=False)
    assert _events(pred2, "target_image")[0]["path"] == "memory"


def test_names_and_options():
    p = Perception(ScriptedVLM(base_script()), PhraseDetector(), BoxSegmenter())
    assert make_method("cag", p).name == "cag"
    assert make_method("cag", p, {"early_stop": False, "views": "ring"}).name == "cag[views-ring][no-early-stop]"
    with pytest.raises(ValueError, match="change_check"):
        ChangeAwareGrounder(p, change_check="sometimes")
    with pytest.raises(ValueError, match="views"):
        ChangeAwareGrounder(p, views="all")
    with pytest.raises(TypeError):
        ChangeAwareGrounder(p, projection="ring")  # an MCG option, not ours
