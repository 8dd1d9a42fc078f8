from __future__ import annotations

import numpy as np

from cgb.benchmark.record import Sample
from cgb.eval.diagnostics import box_object, diagnose, module_table
from cgb.frame import Frame
from cgb.geometry import Box3D, Intrinsics, Pose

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
}


def test_box_object_takes_the_dominant_id():
    assert box_object(FRAMES["cur/0"], [24, 4, 36, 16]) == 7
    assert box_object(FRAMES["cur/0"], [1, 1, 9, 9]) == 9
    assert box_object(FRAMES["cur/0"], [15, 20, 18, 25]) == 0


def test_diagnose_a_successful_mcg_trace():
    trace = {"events": [
        {"module": "query_analysis", "target_class": "Cup", "anchor_classes": ["table"]},
        {"module": "classification", "verifiable": True},
        {"module": "memory_preselection", "kept": ["prev/0", "prev/1"]},
        {"module": "target_image", "frame": "cur/0"},
        {"module": "box_choice", "frame": "cur/0", "box": [25, 5, 35, 15], "boxes": [[2, 2, 8, 8], [25, 5, 35, 15]]},
        {"module": "projection", "stage": "fused"},
    ]}
    d = diagnose(SAMPLE, trace, FRAMES.get, iou=0.4)
    assert d == {"query_analysis": True, "classification": True, "preselection": True, "image_choice": True,
                 "detection": True, "box_choice": True, "projection": True}


def test_diagnose_failures_and_modules_not_run():
    trace = {"events": [
        {"module": "query_analysis", "target_class": "mug", "anchor_classes": ["table"]},
        {"module": "classification", "verifiable": False},
        {"module": "preselection", "kept": ["prev/0"]},  # grounder pre-selection: target not in it
        {"module": "image_selection", "frame": "prev/0"},
        {"module": "box_choice", "frame": "cur/0", "box": [2, 2, 8, 8], "boxes": [[2, 2, 8, 8]]},
    ]}
    d = diagnose(SAMPLE, trace, FRAMES.get, iou=0.1)
    assert d["query_analysis"] is False and d["classification"] is False
    assert d["preselection"] is False and d["image_choice"] is False
    assert d["detection"] is False and d["box_choice"] is False and d["projection"] is False
    empty = diagnose(SAMPLE, {"events": []}, FRAMES.get, iou=0.0)
    assert all(v is None for v in empty.values())


def test_module_table_rates():
    t = module_table([{"query_analysis": True, "detection": None}, {"query_analysis": False, "detection": True}])
    assert t["query_analysis"] == {"runs": 2, "successes": 1, "rate": 50.0}
    assert t["detection"]["runs"] == 1 and t["detection"]["rate"] == 100.0
    assert np.isnan(t["box_choice"]["rate"])
