from __future__ import annotations

import pytest

from cgb.report.metrics import summarize
from cgb.run.rows import anchor_group, row_iou


def _row(sid, iou, *, status="ok", unique=True, relation="closest", ts="static", an="static",
         actions=10, trans=4.0, rot=6.0, pred=True):
    return {"sample_id": sid, "iou": iou, "status": status, "unique": unique, "relation": relation,
            "target_status": ts, "anchor_status": an, "actions": actions, "trans_s": trans,
            "rot_s": rot, "pred_box": [0, 0, 0, 1, 1, 1] if pred else None}


ROWS = [
    _row("a", 0.60, relation="closest"),                         # hit 0.25 and 0.5
    _row("b", 0.30, unique=False, relation="above", ts="moved"),  # hit 0.25 only
    _row("c", 0.25, unique=False, relation="between", an="moved"),  # exactly 0.25 counts
    _row("d", 0.90, status="failed", relation="supported_by", actions=3, trans=1.0, rot=1.0),
    _row("e", None, relation="closest", pred=False, actions=0, trans=0.0, rot=0.0),
    _row("f", 0.10, unique=False, relation="farthest", ts="moved", an="moved"),
]


def test_hand_built_table():
    s = summarize(ROWS)
    assert s.n == 6 and s.failed == 1 and s.no_prediction == 1
    assert s.overall.hits25 == 3 and s.overall.hits50 == 1
    assert s.overall.acc25 == pytest.approx(3 / 6) and s.overall.acc50 == pytest.approx(1 / 6)
    # unique: a (hit, hit), d (failed -> 0), e (none -> 0)
    assert (s.unique.n, s.unique.hits25, s.unique.hits50) == (3, 1, 1)
    # multiple: b (hit), c (hit), f (miss)
    assert (s.multiple.n, s.multiple.hits25, s.multiple.hits50) == (3, 2, 0)
    assert list(s.by_relation) == ["closest", "farthest", "above", "supported_by", "between"]
    assert s.by_relation["closest"].n == 2 and s.by_relation["closest"].acc25 == 0.5
    assert s.by_coarse["horizontal"].n == 3 and s.by_coarse["horizontal"].hits25 == 1
    assert s.by_coarse["support"].hits25 == 0
    assert s.by_target_status["moved"].n == 2 and s.by_target_status["moved"].hits25 == 1
    assert s.by_anchor_status["moved"].n == 2 and s.by_anchor_status["moved"].hits25 == 1
    # Costs: per-sample means in seconds; totals / 1000 s in the paper's unit. Failed rows count.
    assert s.cost.mean("actions") == pytest.approx((10 * 4 + 3 + 0) / 6)
    assert s.cost.mean("trans_s") == pytest.approx((4 * 4 + 1) / 6)
    assert s.cost.mean("total_s") == pytest.approx((10 * 4 + 2) / 6)
    assert s.cost.paper("total_s") == pytest.approx(42 / 1000)
    d = s.to_dict()
    assert d["overall"]["acc25"] == pytest.approx(0.5)
    assert d["cost"]["total_total_ks"] == pytest.approx(0.042)


def test_missing_samples_count_zero():
    s = summarize(ROWS[:1], expected_ids=["a", "zz", "yy"])
    assert s.n == 3 and s.missing == 2 and s.overall.acc25 == pytest.approx(1 / 3)


def test_row_iou_and_anchor_group():
    assert row_iou({"status": "failed", "iou": 1.0}) == 0.0
    assert row_iou({"status": "ok", "iou": None}) == 0.0
    assert anchor_group(["static", "moved"]) == "moved"
    assert anchor_group([]) == "static"
    assert summarize([]).overall.acc25 == 0.0
