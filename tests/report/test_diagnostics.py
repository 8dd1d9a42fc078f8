from __future__ import annotations

import numpy as np

from cgb.benchmark.record import Sample
from cgb.frame import Frame
from cgb.geometry import Box3D, Intrinsics, Pose
from cgb.report.diagnostics import CHAIN, format_rate, module_table, wilson
from cgb.run.measures import box_object, diagnose

INTR = Intrinsics(40, 30, 30.0, 30.0, 19.5, 14.5)


def _frame(ids_box: dict[int, tuple[int, int, int, int]], scan: str, fid: int) -> Frame:
    truth = np.zeros((30, 40), np.int32)
    for oid, (x0, y0, x1, y1) in ids_box.items():
        truth[y0:y1, x0:x1] = oid
    return Frame(np.zeros((30, 40, 3), np.uint8), np.ones((30, 40), np.float32), Pose.identity(), INTR, truth, fid, scan)


SAMPLE = Sample(
    sample_id="s", scene_id="sc", current_scan="cur", previous_scan="prev", utterance="the cup on the table",
    target_id=7, target_label="cup", anchor_ids=[3], anchor_labels=["table"], relation="supported_by",
    gt_box=Box3D([0, 0, 0], [1, 1, 1]),
)

FRAMES = {
    "prev/0": _frame({3: (0, 10, 40, 30)}, "prev", 0),
    "prev/1": _frame({3: (0, 20, 40, 30), 7: (10, 5, 20, 15)}, "prev", 1),
    "cur/0": _frame({7: (25, 5, 35, 15), 9: (2, 2, 8, 8)}, "cur", 0),
    "cur/1": _frame({9: (2, 2, 8, 8)}, "cur", 1),
    "cur/2": _frame({7: (25, 5, 35, 15), 9: (2, 2, 8, 8)}, "cur", 2),
    "cur/3": _frame({9: (2, 2, 8, 8)}, "cur", 3),
}


def test_box_object_is_the_best_overlapping_mask_box():
    assert box_object(FRAMES["cur/0"], [24, 4, 36, 16]) == 7
    assert box_object(FRAMES["cur/0"], [1, 1, 9, 9]) == 9
    assert box_object(FRAMES["cur/0"], [15, 20, 18, 25]) == 0
    # A thin frame-shaped object (a chair's outline) in front of a wall that fills its box:
    # the box is the chair's although most of its pixels are the wall's.
    truth = np.full((30, 40), 2, np.int32)
    truth[5:25, 10:12] = 5
    truth[5:25, 28:30] = 5
    truth[5:7, 10:30] = 5
    frame = Frame(np.zeros((30, 40, 3), np.uint8), np.ones((30, 40), np.float32), Pose.identity(), INTR, truth,
                  0, "cur")
    assert box_object(frame, [10, 5, 29, 24]) == 5
    assert box_object(frame, [0, 0, 39, 29]) == 2


def test_diagnose_a_successful_mcg_trace():
    trace = {"events": [
        {"module": "query_analysis", "target_class": "Cup", "anchor_classes": ["table"]},
        {"module": "classification", "verifiable": True},
        {"module": "memory_preselection", "kept": ["prev/0", "prev/1"]},
        {"module": "observe", "purpose": "revisit_anchor", "count": 1},
        {"module": "observe", "purpose": "sras", "count": 2},  # observations cur/1 and cur/2
        {"module": "target_image", "frame": "cur/2"},
        {"module": "box_choice", "frame": "cur/2", "box": [25, 5, 35, 15], "boxes": [[2, 2, 8, 8], [25, 5, 35, 15]]},
        {"module": "projection", "stage": "fused"},
    ]}
    d = diagnose(SAMPLE, trace, FRAMES.get, iou=0.4)
    assert d == {"query_analysis": True, "classification": True, "view_preselection": True, "image_choice": True,
                 "detection": True, "box_choice": True, "projection": True}


def test_view_preselection_is_the_scan_the_choice_was_made_in():
    base = [{"module": "observe", "purpose": "sras", "count": 3}, {"module": "observe", "purpose": "oss_target",
                                                                    "count": 1}]
    # The chosen image cur/3 belongs to the OSS scan (cur/3 alone): it does not show the target.
    d = diagnose(SAMPLE, {"events": [*base, {"module": "target_image", "frame": "cur/3"}]}, FRAMES.get, 0.0)
    assert d["view_preselection"] is False and d["image_choice"] is False
    # Chosen in the SRAS scan (cur/0 shows the target).
    d = diagnose(SAMPLE, {"events": [*base, {"module": "target_image", "frame": "cur/1"}]}, FRAMES.get, 0.0)
    assert d["view_preselection"] is True and d["image_choice"] is False
    # A revisited remembered view: the memory frames the retrieval chose among.
    ev = [{"module": "memory_preselection", "kept": ["prev/1"]},
          {"module": "observe", "purpose": "revisit_target", "count": 1},
          {"module": "target_image", "frame": "cur/0"}]
    assert diagnose(SAMPLE, {"events": ev}, FRAMES.get, 0.0)["view_preselection"] is True
    # An explicit candidate list wins.
    ev = [{"module": "target_image", "frame": "cur/0", "candidates": ["prev/0"]}]
    d = diagnose(SAMPLE, {"events": ev}, FRAMES.get, 0.0)
    assert d["view_preselection"] is False and d["image_choice"] is True


def test_diagnose_failures_and_modules_not_run():
    trace = {"events": [
        {"module": "query_analysis", "target_class": "lamp", "anchor_classes": ["table"]},
        {"module": "classification", "verifiable": False},
        {"module": "preselection", "kept": ["prev/0"]},  # grounder pre-selection: target not in it
        {"module": "image_selection", "frame": "prev/0"},
        {"module": "box_choice", "frame": "cur/0", "box": [2, 2, 8, 8], "boxes": [[2, 2, 8, 8]]},
    ]}
    d = diagnose(SAMPLE, trace, FRAMES.get, iou=0.1)
    assert d["query_analysis"] is False and d["classification"] is False
    assert d["view_preselection"] is False and d["image_choice"] is False
    assert d["detection"] is False and d["box_choice"] is False and d["projection"] is False
    empty = diagnose(SAMPLE, {"events": []}, FRAMES.get, iou=0.0)
    assert all(v is None for v in empty.values())


def test_query_analysis_compares_categories():
    trace = {"events": [{"module": "query_analysis", "target_class": "Cups", "anchor_classes": ["table"]}]}
    assert diagnose(SAMPLE, trace, FRAMES.get, 0.0)["query_analysis"] is True


def _row(*chain: bool | None, qa: bool | None = True) -> dict[str, bool | None]:
    return {"query_analysis": qa, **dict(zip(CHAIN, chain, strict=False))}


def test_module_table_counts_the_paper_chain():
    rows = [
        _row(True, True, True, True, True),
        _row(True, True, True, False, None),
        _row(True, False, True, True, True),  # wrong image: OD onwards not counted
        _row(False, True, True, True, False),  # target not among the views: VCI onwards not counted
        _row(qa=False),
    ]
    t = module_table(rows)
    assert (t["query_analysis"]["successes"], t["query_analysis"]["runs"]) == (4, 5)
    assert (t["view_preselection"]["successes"], t["view_preselection"]["runs"]) == (3, 4)
    assert (t["image_choice"]["successes"], t["image_choice"]["runs"]) == (2, 3)
    assert (t["detection"]["successes"], t["detection"]["runs"]) == (2, 2)
    assert (t["box_choice"]["successes"], t["box_choice"]["runs"]) == (1, 2)
    assert (t["projection"]["successes"], t["projection"]["runs"]) == (1, 1)
    assert t["mrgs"]["rate"] == 50.0 and t["ms"]["rate"] == 50.0 and t["total"]["rate"] == 25.0
    assert t["view_preselection"]["low"] < 75.0 < t["view_preselection"]["high"]
    assert np.isnan(t["classification"]["rate"])


def test_wilson_interval():
    lo, hi = wilson(80, 100)
    assert 70 < lo < 72 and 86 < hi < 88  # the textbook 71.1-87.0
    assert wilson(0, 10)[0] == 0.0 and wilson(10, 10)[1] == 100.0
    assert format_rate({"runs": 0}) is None
