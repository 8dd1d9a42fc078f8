"""Projection pieces on rendered box rooms: boxes of visible objects, ensemble frames, fusion."""

from __future__ import annotations

import numpy as np
import pytest

from cgb.frame import Frame
from cgb.geometry import Intrinsics, iou_3d, look_at
from cgb.methods.projection import (
    box_of,
    clean_cloud,
    erode_px_for,
    fuse_ensemble,
    mask_to_points,
    match_mask,
    refine_mask,
    select_ensemble_frames,
    visible_share,
)
from cgb.perception.detections import Detections2D

testing = pytest.importorskip("cgb.render.testing")
renderer_mod = pytest.importorskip("cgb.render.renderer")

K = Intrinsics.scannet().scaled(320, 240)
# Box IoU is checked at 640x480: at 320x240 the statistical outlier rule (k = 5,
# std 1.0 after a 10% downsample, as VLM-Grounder) already trims the sparse far
# rows of an obliquely seen table top.
K640 = Intrinsics.scannet().scaled(640, 480)
CHAIR = 11
TABLE = 10


@pytest.fixture(scope="module")
def room():
    yield from _renderer(testing.box_room(), K)


@pytest.fixture(scope="module")
def room640():
    yield from _renderer(testing.box_room(), K640)


def _renderer(scan, k: Intrinsics):
    try:
        r = renderer_mod.Renderer(scan, k)
    except Exception as exc:  # no EGL on this machine
        pytest.skip(f"renderer unavailable: {exc}")
    yield scan, r
    r.release()


@pytest.fixture(scope="module")
def occluded_room():
    """The default room plus a tall screen between the chair and a camera at the room's -y end."""
    specs = [b for b in testing.default_boxes() if b.oid in (1, 2, 3, 4, 5, CHAIR)]
    specs.append(testing.BoxSpec(30, "screen", (-0.8, 0.0, 0.0), (0.7, 0.1, 2.0), (90, 90, 90)))
    yield from _renderer(testing.box_room(specs, scan_id="occluded"), K)


def _object_points(frame: Frame, oid: int) -> np.ndarray:
    """The projection pipeline on a perfect mask of ``oid`` (truth read here, in the test)."""
    mask = refine_mask(frame.truth == oid, erode_px=erode_px_for(frame))
    return clean_cloud(mask_to_points(frame, mask))


@pytest.mark.parametrize(
    "oid, eye",
    [(CHAIR, (-1.2, -0.8, 1.7)), (CHAIR, (1.4, -0.5, 1.5)), (TABLE, (-0.8, -0.9, 1.8)), (TABLE, (1.8, -0.6, 1.6))],
)
def test_fully_visible_object_box_iou(room640, oid, eye):
    scan, r = room640
    obj = scan.objects[oid]
    frame = r.render(look_at(eye, obj.box.center))
    m = frame.truth == oid
    assert m.any() and not (m[0].any() or m[-1].any() or m[:, 0].any() or m[:, -1].any())
    box = box_of(_object_points(frame, oid))
    assert box is not None
    assert iou_3d(box, obj.box) >= 0.7


def test_ensemble_prefers_frames_that_see_the_cloud(room):
    scan, r = room
    chair = scan.objects[CHAIR]
    c = chair.box.center
    ref_frame = r.render(look_at((-1.2, -0.8, 1.7), c))
    ref = _object_points(ref_frame, CHAIR)
    frames = [
        r.render(look_at((1.0, 2.2, 1.5), c + np.array([1.5, 0, 0]))),  # chair at the image edge at best
        r.render(look_at((1.4, -0.5, 1.5), c)),  # sees it well
        r.render(look_at((0.0, 0.0, 1.4), (0.0, -3.0, 1.0))),  # looks away
        r.render(look_at((-1.0, -1.0, 1.6), c)),  # close to the reference view
    ]
    shares = [visible_share(ref, f) for f in frames]
    assert shares[2] == 0.0
    assert min(shares[1], shares[3]) > 0.5
    picked = select_ensemble_frames(ref, frames)
    assert 2 not in picked and picked[0] == 3 and 1 in picked
    assert picked == sorted(picked, key=lambda i: -shares[i])
    assert select_ensemble_frames(ref, frames, max_frames=1) == [3]
    assert select_ensemble_frames(np.zeros((0, 3)), frames) == []


def test_ensemble_rejects_occluded_frames(occluded_room):
    scan, r = occluded_room
    c = scan.objects[CHAIR].box.center
    ref_frame = r.render(look_at((1.4, 2.0, 1.6), c))  # from behind the chair, screen behind it
    ref = _object_points(ref_frame, CHAIR)
    assert len(ref) > 50
    behind_screen = r.render(look_at((0.0, -2.0, 1.2), c))  # chair in view but hidden
    assert (behind_screen.truth == CHAIR).sum() == 0
    clear = r.render(look_at((-1.6, 1.9, 1.5), c))
    assert select_ensemble_frames(ref, [behind_screen, clear]) == [1]
    assert visible_share(ref, behind_screen) < 0.05


class TruthDetector:
    """Test stand-in: one box per instance of the wanted category, from the truth image."""

    name = "test-truth"

    def __init__(self, labels: dict[int, str]) -> None:
        self.labels = labels

    def detect(self, frame: Frame, phrases: list[str]) -> Detections2D:
        boxes, labels = [], []
        for oid in np.unique(frame.truth):
            if self.labels.get(int(oid)) in phrases:
                vs, us = np.nonzero(frame.truth == oid)
                boxes.append([us.min(), vs.min(), us.max(), vs.max()])
                labels.append(self.labels[int(oid)])
        return Detections2D(np.array(boxes, np.float32).reshape(-1, 4), np.full(len(boxes), 0.9), labels)


class TruthSegmenter:
    name = "test-truth"

    def segment(self, frame: Frame, box: np.ndarray, point: np.ndarray | None = None) -> np.ndarray:
        u, v = np.rint(point).astype(int)
        return frame.truth == frame.truth[v, u]


def test_fuse_ensemble_improves_on_the_single_view(room):
    scan, r = room
    chair = scan.objects[CHAIR]
    c = chair.box.center
    ref_frame = r.render(look_at((-1.3, 0.2, 1.2), c))  # side view: one face mostly
    ref = _object_points(ref_frame, CHAIR)
    single = iou_3d(box_of(ref), chair.box)
    frames = [r.render(look_at(eye, c)) for eye in [(1.4, -0.5, 1.5), (1.2, 2.2, 1.6), (0.0, 0.0, 1.4)]]
    labels = {oid: o.label for oid, o in scan.objects.items()}
    res = fuse_ensemble(ref, frames, TruthDetector(labels), TruthSegmenter(), "chair")
    assert res.box is not None and res.used and set(res.used) <= set(res.picked)
    assert all(0.3 <= s <= 1.0 for s in res.overlaps)
    fused = iou_3d(res.box, chair.box)
    assert fused >= 0.7 and fused > single
    # Another category's masks never match the chair's cloud.
    none = fuse_ensemble(ref, frames, TruthDetector(labels), TruthSegmenter(), "bed", include_reference=False)
    assert none.used == [] and none.box is None


class FixedDetector:
    """Test stand-in returning given boxes and scores whatever the phrase."""

    name = "test-fixed"

    def __init__(self, boxes, scores) -> None:
        self.boxes, self.scores = np.asarray(boxes, np.float32), np.asarray(scores, np.float32)

    def detect(self, frame: Frame, phrases: list[str]) -> Detections2D:
        return Detections2D(self.boxes, self.scores, [phrases[0]] * len(self.boxes))


def test_match_mask_ignores_weak_and_oversized_boxes(room):
    scan, r = room
    c = scan.objects[CHAIR].box.center
    ref = _object_points(r.render(look_at((-1.2, -0.8, 1.7), c)), CHAIR)
    frame = r.render(look_at((1.4, -0.5, 1.5), c))
    vs, us = np.nonzero(frame.truth == CHAIR)
    tight = [us.min(), vs.min(), us.max(), vs.max()]
    whole = [0, 0, K.width - 1, K.height - 1]
    seg = TruthSegmenter()
    found = match_mask(frame, ref, FixedDetector([tight], [0.9]), seg, "chair")
    assert found is not None and found[1] > 0.8 and np.array_equal(found[0], frame.truth == CHAIR)
    assert match_mask(frame, ref, FixedDetector([tight], [0.2]), seg, "chair") is None  # score < 0.25
    assert match_mask(frame, ref, FixedDetector([whole], [0.9]), seg, "chair") is None  # > 75% of the image
    assert match_mask(frame, ref, FixedDetector([whole], [0.9]), seg, "chair", max_box_share=1.0) is not None
    # A box beside the object holds none of the cloud's projection.
    aside = [tight[2] + 5, tight[1], min(tight[2] + 40, K.width - 1), tight[3]]
    assert match_mask(frame, ref, FixedDetector([aside], [0.9]), seg, "chair") is None
