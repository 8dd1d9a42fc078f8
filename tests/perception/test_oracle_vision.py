"""Oracle detector and segmenter on rendered frames: boxes are mask boxes, masks follow prompts."""

from __future__ import annotations

import numpy as np
import pytest

from cgb.perception.base import Detector, Segmenter
from cgb.perception.oracle import OracleDetector, OracleSegmenter, frame_evidence, instance_in_box
from tests.perception.oracle_scenes import LABELS, Rooms


@pytest.fixture(scope="module")
def rooms():
    r = Rooms()
    yield r
    r.release()


def mask_box(truth: np.ndarray, obj: int) -> list[float]:
    vs, us = np.nonzero(truth == obj)
    return [us.min(), vs.min(), us.max(), vs.max()]


def test_protocols_and_names():
    det, seg = OracleDetector(LABELS, noise="paper"), OracleSegmenter()
    assert isinstance(det, Detector) and isinstance(seg, Segmenter)
    assert det.name == "oracle/paper" and seg.name == "oracle/none"
    with pytest.raises(ValueError, match="unknown noise preset"):
        OracleDetector(LABELS, noise="loud")


def test_detector_boxes_equal_mask_boxes(rooms):
    frame = rooms.frame("all")
    dets = OracleDetector(LABELS).detect(frame, ["chairs", "cup", "Chair"])
    assert dets.labels == ["chairs", "chairs", "cup"]  # one phrase per category; label = phrase
    assert np.allclose(dets.scores, 0.9)
    expected = [mask_box(frame.truth, i) for i in (11, 12, 20)]
    assert np.array_equal(dets.xyxy, np.array(expected, np.float32))


def test_detector_ignores_tiny_and_absent(rooms):
    frame = rooms.frame("sofa")
    assert len(OracleDetector(LABELS).detect(frame, ["chair", "cup"])) == 0
    truth = frame.truth.copy()
    truth[:] = 1
    truth[0, 0] = 30  # one pixel of sofa: below 0.05% of the image
    tiny = type(frame)(frame.rgb, frame.depth, frame.pose, frame.intrinsics, truth, 99, frame.scan_id)
    assert len(OracleDetector(LABELS).detect(tiny, ["sofa"])) == 0


def test_segmenter_follows_box_and_point(rooms):
    frame = rooms.frame("all")
    ev = frame_evidence(frame)
    seg = OracleSegmenter()
    table_box = np.array(ev.seen[10].bbox, float)
    mask = seg.segment(frame, table_box)
    assert np.array_equal(mask, frame.truth == 10)
    # A point on the cup, whose pixels fit the box poorly: the box wins.
    vs, us = np.nonzero(frame.truth == 20)
    mask = seg.segment(frame, table_box, np.array([us[0], vs[0]]))
    assert np.array_equal(mask, frame.truth == 10)
    # The cup's own box and point give the cup.
    cup_box = np.array(ev.seen[20].bbox, float)
    assert np.array_equal(seg.segment(frame, cup_box, np.array([us[0], vs[0]])), frame.truth == 20)
    # Masks stay inside the box plus the margin.
    small = table_box.copy()
    small[2] = small[0] + 10
    m = seg.segment(frame, small)
    assert m.any() and not m[:, int(small[2]) + 4 :].any()
    assert instance_in_box(frame.truth, np.array([0, 0, 3, 3])) in (0, 5)


def test_segmenter_bleed_is_seeded(rooms):
    frame = rooms.frame("all")
    box = np.array(frame_evidence(frame).seen[10].bbox, float)
    a = OracleSegmenter(noise="paper", seed=3).segment(frame, box)
    b = OracleSegmenter(noise="paper", seed=3).segment(frame, box)
    assert np.array_equal(a, b)
    exact = frame.truth == 10
    masks = [OracleSegmenter(noise="paper", seed=s).segment(frame, box) for s in range(6)]
    assert all((m | exact).sum() == m.sum() for m in masks)  # bleed only adds pixels
    assert any(m.sum() > exact.sum() for m in masks)


def test_vision_needs_truth(rooms):
    frame = rooms.frame("all").without_truth()
    with pytest.raises(ValueError, match="truth"):
        OracleDetector(LABELS).detect(frame, ["chair"])
    with pytest.raises(ValueError, match="truth"):
        OracleSegmenter().segment(frame, np.array([0, 0, 10, 10]))


def test_box_maps_to_the_object_not_what_surrounds_it(rooms):
    # A plus-shaped object on a large one: the large one fills the box corners too.
    truth = np.full((72, 96), 26, np.int32)
    truth[30:41, 44:47] = 28
    truth[34:37, 40:51] = 28
    box = np.array([40, 30, 50, 40], float)
    assert instance_in_box(truth, box) == 28
    assert instance_in_box(truth, np.array([0, 0, 95, 71], float)) == 26
    frame = rooms.frame("all")  # the cup on the table
    assert instance_in_box(frame.truth, np.array(frame_evidence(frame).seen[20].bbox, float)) == 20
