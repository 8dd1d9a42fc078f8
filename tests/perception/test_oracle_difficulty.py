"""The ``vlm`` preset: errors grow with each difficulty factor (measured over many seeded draws)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cgb.frame import Frame
from cgb.geometry import Intrinsics, pose_from_yaw_pitch
from cgb.perception import questions as q
from cgb.perception.oracle import PRESETS, Difficulty, OracleDetector, OracleVLM
from cgb.perception.oracle.noise import question_rng

VLM = PRESETS["vlm"]
EASY = Difficulty()

#: For each factor, difficulties from easy to hard.
LADDERS = {
    "margin": [Difficulty(margin_m=m) for m in (None, 1.0, 0.4, 0.1, 0.0)],
    "visible fraction": [Difficulty(visible_fraction=v) for v in (1.0, 0.8, 0.5, 0.2)],
    "size": [Difficulty(size_px=s) for s in (200, 40, 20, 8)],
    "distractors": [Difficulty(distractors=n) for n in (0, 1, 3, 6)],
    "images": [Difficulty(views=n) for n in (1, 4, 20, 160)],
    "detail": [Difficulty(low_detail=False), Difficulty(low_detail=True)],
    "darkness": [Difficulty(brightness=b) for b in (0.5, 0.1, 0.03)],
    "contrast": [Difficulty(contrast=c) for c in (0.3, 0.03, 0.005)],
}


def measured_rate(base: float, d: Difficulty, n: int = 3000) -> float:
    p = VLM.error_probability(base, d)
    return float(np.mean([question_rng(7, "draw", i).random() < p for i in range(n)]))


@pytest.mark.parametrize("factor", sorted(LADDERS))
def test_error_probability_grows_with_each_factor(factor):
    ladder = LADDERS[factor]
    probs = [VLM.error_probability(VLM.image_choice_error, d) for d in ladder]
    assert all(a < b for a, b in zip(probs, probs[1:], strict=False)), (factor, probs)
    rates = [measured_rate(VLM.image_choice_error, d) for d in ladder]
    assert all(b >= a - 0.01 for a, b in zip(rates, rates[1:], strict=False)), (factor, rates)
    assert rates[-1] > rates[0] + 0.03, (factor, rates)


def test_flat_presets_ignore_difficulty():
    hard = Difficulty(margin_m=0.0, visible_fraction=0.1, size_px=5, distractors=6, views=160, low_detail=True)
    paper = PRESETS["paper"]
    assert paper.error_probability(paper.image_choice_error, hard) == paper.image_choice_error
    assert PRESETS["none"].error_probability(0.0, hard) == 0.0
    assert VLM.error_probability(VLM.image_choice_error, EASY) == pytest.approx(VLM.image_choice_error)


# -- end to end: the oracle VLM and detector on synthetic frames ---------------------------
K = Intrinsics.scannet().scaled(192, 144)
LABELS = {"s": {1: "floor", 7: "table", 8: "cup", 9: "cup", 10: "cup", 11: "chair"}}
GREYS = {1: 90, 7: 150, 8: 230, 9: 230, 10: 230, 11: 60}


def frame(fid: int, rects: dict[int, tuple[int, int, int, int]]) -> Frame:
    """Floor everywhere, rectangles (u0, v0, u1, v1) of objects, planar depth 2 m."""
    truth = np.ones((144, 192), np.int32)
    for i, (u0, v0, u1, v1) in rects.items():
        truth[v0:v1 + 1, u0:u1 + 1] = i
    rgb = np.repeat(np.vectorize(lambda i: GREYS[int(i)])(truth)[..., None], 3, axis=2).astype(np.uint8)
    pose = pose_from_yaw_pitch(np.array([0.0, 0.0, 1.4]), math.pi / 2, 0.0)
    return Frame(rgb, np.full((144, 192), 2.0, np.float32), pose, K, truth, fid, "s")


TABLE = (40, 60, 110, 120)
NEAR_CUP = (112, 70, 127, 85)  # right beside the table
CHAIR = (150, 40, 185, 120)


def wrong_rate(frames: list[Frame], n: int = 300, detail: str = "high") -> float:
    """Share of ``n`` draws (``repeat``) whose image choice misses image 0's near cup."""
    vlm = OracleVLM(LABELS, noise="vlm", seed=3, detail=detail)
    ids = list(range(len(frames)))
    wrong = sum(
        vlm.ask(q.ImageSelection(images=frames, image_ids=ids, query="the cup closest to the table",
                                 target_class="cup", anchor_classes=["table"], repeat=i)).image_id != 0
        for i in range(n)
    )
    return wrong / n


def target_and_others(k: int, rects: dict | None = None) -> list[Frame]:
    return [frame(0, rects or {7: TABLE, 8: NEAR_CUP})] + [frame(j + 1, {11: CHAIR}) for j in range(k)]


def test_image_choice_errs_more_among_more_images():
    few, many = (wrong_rate(target_and_others(k)) for k in (1, 19))
    assert many > few + 0.03, (few, many)


def test_image_choice_errs_more_with_low_detail():
    frames = target_and_others(5)
    high, low = wrong_rate(frames), wrong_rate(frames, detail="low")
    assert low > high + 0.03, (high, low)


def test_image_choice_errs_more_with_a_close_runner_up():
    # A second cup in another image, on the table's other side: nearly as close, or far away.
    def frames(u0):
        return [frame(0, {7: TABLE, 8: NEAR_CUP}), frame(1, {7: TABLE, 9: (u0, 90, u0 + 15, 105)})]
    clear, close = wrong_rate(frames(0)), wrong_rate(frames(22))
    assert close > clear + 0.05, (clear, close)


def test_image_choice_errs_more_with_a_small_or_cut_target():
    big = wrong_rate(target_and_others(3))
    small = wrong_rate(target_and_others(3, {7: TABLE, 8: (112, 70, 118, 76)}))
    cut = wrong_rate(target_and_others(3, {7: (60, 60, 180, 120), 8: (181, 70, 191, 85)}))
    assert small > big + 0.03 and cut > big + 0.03, (big, small, cut)


def test_detector_misses_small_and_dark_objects_more():
    det = OracleDetector(LABELS, noise="vlm", seed=1)

    def miss(rect, dark=False, n=300):
        base = frame(0, {8: rect})
        rgb = base.rgb // 40 if dark else base.rgb
        missed = 0
        for i in range(n):  # one frame per draw: the detector's draws are seeded by the frame
            f = Frame(rgb, base.depth, base.pose, base.intrinsics, base.truth, i, "s")
            d = det.detect(f, ["cup"])
            missed += not any(s > 0.8 for s in d.scores)
        return missed / n

    big, small = miss((60, 40, 120, 100)), miss((60, 40, 69, 49))
    dark = miss((60, 40, 120, 100), dark=True)
    assert small > big + 0.03 and dark > big + 0.03, (big, small, dark)


def test_vlm_answers_are_deterministic_per_seed():
    frames = target_and_others(7)
    question = q.ImageSelection(images=frames, image_ids=list(range(8)), query="the cup closest to the table",
                                target_class="cup", anchor_classes=["table"])
    answers = {OracleVLM(LABELS, noise="vlm", seed=s).ask(question).image_id for s in range(40)}
    assert len(answers) > 1  # some seeds err
    for s in range(10):
        a = OracleVLM(LABELS, noise="vlm", seed=s).ask(question)
        b = OracleVLM(LABELS, noise="vlm", seed=s).ask(question)
        assert (a.image_id, a.description) == (b.image_id, b.description)
