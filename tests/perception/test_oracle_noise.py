"""Oracle noise: `none` is exact, presets are reproducible per seed, `paper` rates are near the paper's."""

from __future__ import annotations

import numpy as np
import pytest

from cgb.frame import Frame
from cgb.geometry import Intrinsics, pose_from_yaw_pitch
from cgb.perception import questions as q
from cgb.perception.detections import box_iou_2d
from cgb.perception.oracle import PRESETS, NoiseModel, OracleDetector, OracleVLM

K = Intrinsics.scannet().scaled(96, 72)
LABELS = {"s": {1: "floor", 7: "table", 8: "cup", 9: "chair", 10: "chair"}}
RECTS = {7: (10, 30, 50, 60), 8: (20, 20, 30, 29), 9: (60, 25, 75, 60), 10: (80, 30, 90, 60)}


def frame(frame_id: int, ids=(7, 8, 9, 10), shift: int = 0) -> Frame:
    """Synthetic frame: floor everywhere, rectangles of ``ids``, planar depth 2 m."""
    truth = np.ones((72, 96), np.int32)
    for i in ids:
        u0, v0, u1, v1 = RECTS[i]
        truth[v0 : v1 + 1, u0 + shift : u1 + 1 + shift] = i
    depth = np.full((72, 96), 2.0, np.float32)
    pose = pose_from_yaw_pitch(np.array([0.0, 0.0, 1.4]), np.pi / 2, 0.0)
    rgb = np.zeros((72, 96, 3), np.uint8)
    return Frame(rgb, depth, pose, K, truth, frame_id, "s")


def true_box(i: int) -> np.ndarray:
    return np.array(RECTS[i], np.float32)


def test_presets_and_validation():
    assert PRESETS["none"].exact and not PRESETS["paper"].exact
    assert PRESETS["paper"].miss_rate == pytest.approx(0.08)
    with pytest.raises(ValueError, match="miss_rate"):
        NoiseModel(miss_rate=1.5)
    with pytest.raises(ValueError, match="box_jitter_px"):
        NoiseModel(box_jitter_px=-1)


def test_none_is_exact():
    det = OracleDetector(LABELS, noise="none", seed=5)
    for fid in range(30):
        d = det.detect(frame(fid), ["chair", "cup"])
        assert np.array_equal(d.xyxy, np.stack([true_box(9), true_box(10), true_box(8)]))
        assert d.labels == ["chair", "chair", "cup"]


def test_paper_noise_is_reproducible_per_seed_and_order_free():
    frames = [frame(fid) for fid in range(40)]

    def run(seed, order):
        det = OracleDetector(LABELS, noise="paper", seed=seed)
        out = {fid: det.detect(frames[fid], ["chair", "cup"]) for fid in order}
        return [(out[f].xyxy.tolist(), out[f].labels, out[f].scores.tolist()) for f in range(40)]

    a = run(1, range(40))
    assert a == run(1, reversed(range(40)))
    assert a != run(2, range(40))
    assert any(x[0] != [true_box(9).tolist(), true_box(10).tolist(), true_box(8).tolist()] for x in a)


def test_paper_detection_misses_at_the_preset_rate():
    det = OracleDetector(LABELS, noise="paper", seed=0)
    hits = 0
    n = 600
    for fid in range(n):
        d = det.detect(frame(fid, ids=(7, 8)), ["cup"])
        hits += bool(len(d)) and bool((box_iou_2d(d.xyxy, true_box(8)[None]) >= 0.5).any())
    assert abs(hits / n - (1 - PRESETS["paper"].miss_rate)) < 0.03


def _selection(fid: int, repeat: int = 0) -> q.ImageSelection:
    frames = [frame(fid * 5 + k, ids=(7, 8) if k == 2 else (9,)) for k in range(5)]
    return q.ImageSelection(images=frames, image_ids=[0, 1, 2, 3, 4], query="the cup closest to the table",
                            target_class="cup", anchor_classes=["table"], repeat=repeat)


def test_paper_image_choice_rate_near_80_percent():
    exact, noisy = OracleVLM(LABELS), OracleVLM(LABELS, noise="paper", seed=0)
    n = 500
    assert all(exact.ask(_selection(i)).image_id == 2 for i in range(20))
    right = sum(noisy.ask(_selection(i)).image_id == 2 for i in range(n))
    assert abs(right / n - 0.80) < 0.05


def test_repeat_is_a_fresh_draw_and_asks_are_order_free():
    vlm = OracleVLM(LABELS, noise="paper", seed=4)
    first = [vlm.ask(_selection(i)).image_id for i in range(60)]
    again = [vlm.ask(_selection(i)).image_id for i in reversed(range(60))][::-1]
    assert first == again
    repeats = [vlm.ask(_selection(i, repeat=1)).image_id for i in range(60)]
    assert repeats != first


def test_paper_box_choice_errs_at_the_preset_rate():
    vlm = OracleVLM(LABELS, noise="paper", seed=0)
    det = OracleDetector(LABELS)
    n, right = 800, 0
    for fid in range(n):
        f = frame(fid)
        dets = det.detect(f, ["chair", "cup", "table"])
        ans = vlm.ask(q.BoxChoice(query="the chair closest to the table", target_class="chair",
                                  image=f, detections=dets))
        right += ans.box_index is not None and np.array_equal(dets.xyxy[ans.box_index], true_box(9))
    assert abs(right / n - (1 - PRESETS["paper"].box_choice_error)) < 0.03


def test_compare_flips_at_the_preset_rate():
    vlm = OracleVLM(LABELS, noise=NoiseModel(name="flip", compare_flip_rate=0.3), seed=0)
    n = 400
    same = sum(vlm.ask(q.Compare(object_class="chair", before=frame(i), after=frame(i + 10_000))).same_position
               for i in range(n))
    assert abs(same / n - 0.7) < 0.07
    moved = OracleVLM(LABELS).ask(q.Compare(object_class="cup", before=frame(0, ids=(8,)),
                                            after=frame(1, ids=(8,), shift=30)))
    assert not moved.same_position
