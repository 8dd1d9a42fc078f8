"""OracleVLM on rendered box rooms: image choice, relations on 3D evidence, compare, boxes."""

from __future__ import annotations

import numpy as np
import pytest

from cgb.frame import Frame
from cgb.perception import questions as q
from cgb.perception.oracle import OracleDetector, OracleVLM, frame_evidence
from tests.perception.oracle_scenes import LABELS, Rooms


@pytest.fixture(scope="module")
def rooms():
    r = Rooms()
    yield r
    r.release()


@pytest.fixture(scope="module")
def vlm():
    return OracleVLM(LABELS)


def select(vlm, frames, query, target="chair", anchors=("table",), ids=None):
    ids = ids or [100 + i for i in range(len(frames))]
    return vlm.ask(q.ImageSelection(images=frames, image_ids=ids, query=query, target_class=target,
                                    anchor_classes=list(anchors)))


def chosen_instance(vlm, frame, query, target="chair"):
    """The objectId behind the box the oracle chooses on ``frame``."""
    dets = OracleDetector(LABELS).detect(frame, [target])
    ans = vlm.ask(q.BoxChoice(query=query, target_class=target, image=frame, detections=dets))
    assert ans.valid and ans.box_index is not None
    box = dets.xyxy[ans.box_index]
    ev = frame_evidence(frame)
    return next(i for i, o in ev.seen.items() if np.allclose(o.bbox, box))


def test_chooses_the_frame_where_the_target_is_visible(rooms, vlm):
    frames = rooms.frames(["sofa", "all", "sofa"])
    ans = select(vlm, frames, "the chair closest to the table")
    assert ans.valid and ans.found and ans.image_id == 101
    assert ans.usage is not None and ans.usage.calls == 1 and ans.usage.prompt_tokens == 0
    assert "chair" in ans.description


def test_not_found_when_no_frame_shows_the_target(rooms, vlm):
    frames = rooms.frames(["sofa", "sofa"])
    for question in (
        q.ImageSelection(images=frames, image_ids=[0, 1], query="the chair closest to the table",
                         target_class="chair", anchor_classes=["table"]),
        q.SRASTargetChoice(images=frames, image_ids=[0, 1], query="the chair closest to the table",
                           target_class="chair", anchor_class="table"),
        q.OSSSelection(images=frames, image_ids=[0, 1], query="the chair closest to the table",
                       target_class="chair", anchor_class="table"),
        q.OSSSelection(images=frames, image_ids=[0, 1], query="the chair closest to the table",
                       target_class="chair", anchor_class="table", seek="anchor"),
    ):
        ans = vlm.ask(question)
        assert ans.valid and ans.image_id is None and not ans.found
    fb = vlm.ask(q.FallbackChoice(images=frames, image_ids=[0, 1], query="the chair closest to the table",
                                  target_class="chair"))
    assert fb.match == "none" and fb.image_id is None


def test_closest_and_farthest_judged_in_the_image(rooms, vlm):
    frame = rooms.frame("all")
    assert chosen_instance(vlm, frame, "the chair closest to the table") == 11
    assert chosen_instance(vlm, frame, "the chair farthest from the table") == 12


def test_relations_are_judged_within_an_image_not_across_images(rooms, vlm):
    # far_chair shows the far chair without the table, near_pair the table and the near chair:
    # no image shows both chairs with the table, so the far chair cannot be judged against it.
    frames = rooms.frames(["far_chair", "near_pair"])
    near = select(vlm, frames, "the chair nearest to the table")
    far = select(vlm, frames, "the chair furthest from the table")
    assert near.found and near.image_id == 101
    assert far.found and far.image_id == 101  # the only chair seen with the table
    # With a view of both chairs and the table, the far one is named, in that view.
    frames = rooms.frames(["far_chair", "near_pair", "all"])
    far = select(vlm, frames, "the chair furthest from the table")
    assert far.found and far.image_id == 102 and "right" in far.description


def test_anchor_unseen_gives_a_guess_not_a_find(rooms, vlm):
    frames = rooms.frames(["sofa", "far_chair"])
    ans = select(vlm, frames, "the chair closest to the table")
    assert ans.image_id == 101 and not ans.found


def test_verifiable_retrieval_support(rooms, vlm):
    frames = rooms.frames(["sofa", "floor_cup", "all"])
    ans = vlm.ask(q.VerifiableRetrieval(images=frames, image_ids=[5, 6, 7], query="the cup on the table",
                                        target_class="cup", anchor_class="table"))
    assert ans.found and ans.target_image_id == 7 and ans.anchor_image_id == 7
    assert ans.description
    # Without the table in view, the support cannot be verified; the clearest cup is still named.
    ans = vlm.ask(q.VerifiableRetrieval(images=frames[:2], image_ids=[5, 6], query="the cup on the table",
                                        target_class="cup", anchor_class="table"))
    assert not ans.found and ans.target_image_id is None and ans.target_class_image_id == 6


def test_unverifiable_retrieval_ranks_anchor_views(rooms, vlm):
    frames = rooms.frames(["sofa", "all", "near_pair", "far_chair"])
    ans = vlm.ask(q.UnverifiableRetrieval(images=frames, image_ids=[0, 1, 2, 3],
                                          query="the chair closest to the table",
                                          target_class="chair", anchor_class="table"))
    # near_pair shows the table larger, but cut by the border: half visibility, ranked second.
    assert ans.anchor_image_ids == [1, 2]
    assert ans.target_class_image_id in (2, 3)


def test_oss_seek_anchor_and_fallback(rooms, vlm):
    frames = rooms.frames(["sofa", "all", "near_pair"])
    ans = vlm.ask(q.OSSSelection(images=frames, image_ids=[0, 1, 2], query="the cup on the table",
                                 target_class="cup", anchor_class="table", seek="anchor"))
    assert ans.found and ans.image_id == 1  # near_pair cuts the table
    fb = vlm.ask(q.FallbackChoice(images=frames, image_ids=[0, 1, 2], query="the cup on the table",
                                  target_class="cup"))
    assert fb.match == "query" and fb.image_id in (1, 2)
    fb = vlm.ask(q.FallbackChoice(images=frames, image_ids=[0, 1, 2], query="the cup on the sofa",
                                  target_class="cup"))
    assert fb.match == "class"


def test_compare_detects_a_moved_object(rooms, vlm):
    moved = vlm.ask(q.Compare(object_class="chair", before=rooms.frame("far_chair", "scan-a"),
                              after=rooms.frame("far_chair", "scan-b")))
    static = vlm.ask(q.Compare(object_class="table", before=rooms.frame("all", "scan-a"),
                               after=rooms.frame("all", "scan-b")))
    absent = vlm.ask(q.Compare(object_class="sofa", before=rooms.frame("all", "scan-a"),
                               after=rooms.frame("all", "scan-b")))
    assert not moved.same_position and static.same_position and not absent.same_position


def test_good_views_follow_the_target_point(rooms, vlm):
    frames = rooms.frames(["all", "sofa", "near_pair", "far_chair", "floor_cup"])
    ids = [10, 11, 12, 13, 14]
    near = vlm.ask(q.GoodViews(images=frames, image_ids=ids, target_class="chair",
                               target_point=np.array([-0.8, 1.4, 0.45])))
    far = vlm.ask(q.GoodViews(images=frames, image_ids=ids, target_class="chair",
                              target_point=np.array([2.0, 1.4, 0.45]), max_views=1))
    assert near.image_ids == [12, 10, 14]  # by pixel count
    assert far.image_ids == [13]
    nowhere = vlm.ask(q.GoodViews(images=frames, image_ids=ids, target_class="chair",
                                  target_point=np.array([0.0, -2.5, 0.4])))
    assert nowhere.image_ids == []


def test_good_views_reidentify_the_reference_object(rooms, vlm):
    ref = rooms.frame("all")
    box = np.array(frame_evidence(ref).seen[12].bbox, float)
    frames = rooms.frames(["near_pair", "far_chair"])
    ans = vlm.ask(q.GoodViews(images=frames, image_ids=[1, 2], target_class="chair",
                              reference=ref, reference_box=box))
    assert ans.image_ids == [2]


def test_size_limit_and_category_judge(rooms, vlm):
    frame = rooms.frame("sofa")
    ev = frame_evidence(frame)
    sofa = vlm.ask(q.SizeLimit(target_class="sofa", image=frame, box=np.array(ev.seen[30].bbox, float)))
    assert sofa.large
    cup_frame = rooms.frame("all")
    cup = vlm.ask(q.SizeLimit(target_class="cup", image=cup_frame,
                              box=np.array(frame_evidence(cup_frame).seen[20].bbox, float)))
    assert not cup.large and not cup.cut_off
    judge = vlm.ask(q.CategoryJudge(target_class="sofa", candidates=["couch", "Sofas", "chair", "table"]))
    assert judge.matching == ["couch", "Sofas"]


def test_box_choice_without_target_class_boxes(rooms, vlm):
    frame = rooms.frame("all")
    dets = OracleDetector(LABELS).detect(frame, ["table"])
    ans = vlm.ask(q.BoxChoice(query="the chair closest to the table", target_class="chair",
                              image=frame, detections=dets))
    assert ans.valid and ans.box_index is None


def test_text_questions(vlm):
    qa = vlm.ask(q.QueryAnalysis(query="The lamp that is between the bed and the sofa."))
    assert (qa.target_class, qa.anchor_classes, qa.relation) == ("lamp", ["bed", "sofa"], "between")
    assert vlm.ask(q.QueryClassification(query="the cup on top of the desk")).verifiable
    assert not vlm.ask(q.QueryClassification(query="the chair closest to the desk")).verifiable
    assert vlm.ask(q.RelationParsing(query="the box under and supporting the lamp")).direction == "down"
    plain = vlm.ask(q.QueryAnalysis(query="the red chair"))
    assert plain.valid and (plain.target_class, plain.anchor_classes, plain.conditions) == ("chair", [], ["red"])
    bad = vlm.ask(q.QueryAnalysis(query="closest to the table"))
    assert not bad.valid and bad.error
    assert not vlm.ask(q.RelationParsing(query="the red chair")).valid


def test_needs_truth_and_labels(rooms, vlm):
    frame = rooms.frame("all")
    with pytest.raises(ValueError, match="truth"):
        select(vlm, [frame.without_truth()], "the chair closest to the table")
    with pytest.raises(ValueError, match="no labels for scan"):
        select(OracleVLM({}), [frame], "the chair closest to the table")


def test_box_choice_follows_the_description_of_the_chosen_image(rooms, vlm):
    frames = rooms.frames(["far_chair", "near_pair"])
    far = select(vlm, frames, "the chair furthest from the table")
    assert "centred at" in far.description
    # A view of both chairs where the table is not recognised: the relation cannot be
    # resolved here, so the description of the earlier choice decides.
    full = rooms.frame("all")
    truth = np.where(full.truth == 10, 0, full.truth)
    frame = Frame(full.rgb, full.depth, full.pose, full.intrinsics, truth, 7, full.scan_id)
    dets = OracleDetector(LABELS).detect(frame, ["chair"])
    owners = [11, 12]  # the detector lists instances in objectId order
    assert len(dets) == 2

    def pick(description):
        ans = vlm.ask(q.BoxChoice(query="the chair furthest from the table", target_class="chair",
                                  image=frame, detections=dets, description=description))
        return owners[ans.box_index]

    seen = frame_evidence(frame).seen
    best = max(owners, key=lambda i: seen[i].visible_fraction * seen[i].pixels ** 0.5)
    assert pick("") == best  # no help: the best-shown chair (visible fraction x size)
    assert pick("The chair is in the middle right of image 3, centred at 92% of the width and 50% of the height.") == 12
    assert pick("The chair is in the middle left of image 3, centred at 8% of the width and 50% of the height.") == 11


def test_usage_adds_up():
    from cgb.perception.questions import NO_USAGE, Usage

    a = Usage(prompt_tokens=3, completion_tokens=1, cost_usd=0.5)
    b = Usage(prompt_tokens=2, cost_usd=0.25, cached=True, calls=2)
    assert a + b == Usage(prompt_tokens=5, completion_tokens=1, cost_usd=0.75, cached=True, calls=3)
    assert sum([a, b], NO_USAGE) == a + b and NO_USAGE + a == a
    assert Usage.of(object()) == Usage() and Usage.of(type("A", (), {"usage": b})()) is b
