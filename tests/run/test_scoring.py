"""Scores come from the numbers a method returns, never from its objects (issue 25, item 1)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cgb.cli import app
from cgb.geometry import Box3D, InvalidBox, iou_3d, scored_box
from cgb.methods.base import Prediction
from cgb.run.measures import InvalidAnswer, answer_box, iou_of
from cgb.run.runner import RunConfig, run
from cgb.run.store import ResultStore
from tests.run.benchfix import FACTORY, SIZE, DuckBox, LyingBox, make_bench, raw_box

METHOD = "tests.run.benchfix:Answer"


@pytest.fixture(scope="module")
def bench(tmp_path_factory) -> Path:
    return make_bench(tmp_path_factory.mktemp("bench"))


def _rows(bench: Path, out: Path, **options) -> list[dict]:
    cfg = RunConfig(bench=bench, out=out, method=METHOD, method_options=options, perception_factory=FACTORY,
                    workers=0, render_size=SIZE)
    run(cfg, progress=False)
    return ResultStore(out / "results.sqlite").rows()


def test_a_box_lying_about_its_volume_scores_its_true_iou():
    gt = Box3D([0, 0, 1], [1, 1, 2])
    liar = LyingBox([0, 0, 1], [1e4, 1e4, 1e4])
    true = 2 / 1e12
    assert iou_3d(liar, gt) == pytest.approx(true) and iou_3d(gt, liar) == pytest.approx(true)
    fresh = scored_box(liar)
    assert type(fresh) is Box3D and fresh.volume == pytest.approx(1e12)
    assert iou_of(answer_box(Prediction(liar)), gt) == pytest.approx(true)


def test_lying_box_in_a_run_is_scored_by_its_numbers(bench, tmp_path):
    rows = _rows(bench, tmp_path / "run", kind="lying")
    assert len(rows) == 6 and all(r["status"] == "ok" for r in rows)
    assert all(0 <= r["iou"] < 1e-6 for r in rows)  # before: IoU up to 4e8, Acc@0.25 = 100%
    assert all(r["pred_box"] == [0, 0, 1, 1e4, 1e4, 1e4] for r in rows)


@pytest.mark.parametrize("kind, via, reason", [
    ("duck", "prediction", "DuckBox, not a cgb.geometry.Box3D"),
    ("text", "prediction", "str, not a cgb.geometry.Box3D"),
    ("duck", "submit", "submit: the answer is a tests.run.benchfix.DuckBox"),
    ("nan", "prediction", "non-finite numbers"),
    ("inf", "prediction", "non-finite numbers"),
    ("nan", "submit", "non-finite numbers"),
    ("negative", "prediction", "negative size"),
    ("lying", "raw", "not a cgb.methods.base.Prediction"),
])
def test_unscorable_answers_are_failed_samples_with_a_reason(bench, tmp_path, kind, via, reason):
    rows = _rows(bench, tmp_path / "run", kind=kind, via=via)
    assert len(rows) == 6
    assert all(r["status"] == "failed" and r["iou"] == 0.0 for r in rows), rows[0]
    assert all(reason in r["error"] for r in rows), rows[0]["error"]
    assert all(r["pred_box"] is None for r in rows)


def test_a_zero_size_box_is_an_answer_with_iou_zero(bench, tmp_path):
    rows = _rows(bench, tmp_path / "run", kind="zero")
    assert all(r["status"] == "ok" and r["iou"] == 0.0 and r["pred_box"] == [0, 0, 0.5, 0, 0, 0] for r in rows)


def test_scored_box_rejects_what_is_no_box():
    for bad in (DuckBox(), [0, 0, 0, 1, 1, 1], raw_box([np.nan, 0, 0], [1, 1, 1]), raw_box([0, 0, 0], [1, -1, 1]),
                raw_box([0, 0], [1, 1, 1])):
        with pytest.raises(InvalidBox):
            scored_box(bad)
    with pytest.raises(InvalidAnswer, match="Trace"):
        answer_box(Prediction(None, trace="junk"))  # type: ignore[arg-type]
    assert scored_box(None) is None and answer_box(Prediction(None)) is None


def test_cli_run_with_nan_boxes_exits_non_zero_and_prints_why(bench, tmp_path):
    r = CliRunner().invoke(app, ["run", str(bench), "-m", METHOD, "-o", str(tmp_path / "run"), "-j", "0",
                                 "--size", "96x72", "--perception-factory", FACTORY, "--quiet", "-O", "kind=nan"])
    assert r.exit_code == 1, r.output
    assert "non-finite numbers" in r.output and "6 of 6 samples failed: 6 InvalidAnswer" in r.output


def test_a_row_with_a_non_finite_cost_is_stored_failed_and_counted(bench, tmp_path):
    cfg = RunConfig(bench=bench, out=tmp_path / "run", method=METHOD, perception_factory=FACTORY, workers=0,
                    render_size=SIZE, method_options={"kind": "zero", "cost": float("nan")})
    seen: list[dict] = []
    o = run(cfg, progress=False, on_row=seen.append)
    assert (o.done, o.failed) == (6, 6) and all(r["status"] == "failed" for r in seen)
    rows = ResultStore(tmp_path / "run" / "results.sqlite").rows()
    assert all(r["status"] == "failed" and "non-finite number(s) in cost_usd" in r["error"] for r in rows)


def _strict(text: str) -> object:
    def no_constant(c: str) -> None:
        raise ValueError(f"bare {c} in JSON")
    return json.loads(text, parse_constant=no_constant)


def test_store_never_holds_non_finite_ok_numbers(tmp_path):
    base = {"sample_id": "a", "method": "m", "perception": "p", "config_hash": "h", "status": "ok"}
    with ResultStore(tmp_path / "results.sqlite") as s:
        with pytest.raises(ValueError, match="non-finite number.*iou"):
            s.put({**base, "iou": float("nan")})
        with pytest.raises(ValueError, match="pred_box"):
            s.put({**base, "iou": 0.0, "pred_box": [0, 0, 0, 1, float("inf"), 1]})
        s.put({**base, "iou": 0.0, "trace": {"events": [{"module": "x", "score": float("nan")}]}})
        text = s._db.execute("SELECT trace FROM results").fetchone()[0]
    assert _strict(text)["events"][0]["score"] is None


def _old_row_with_nan(out: Path) -> None:
    """A run folder whose store holds an ok row with non-finite numbers (as older versions wrote them)."""
    with ResultStore(out / "results.sqlite") as s:
        s.put({"sample_id": "a", "method": "noop", "perception": "oracle", "config_hash": "h", "status": "ok",
               "iou": 0.1, "actions": 1, "total_s": 2.0})
        s._db.execute("UPDATE results SET iou = ?, pred_box = ?, cost_usd = ?",
                      (float("inf"), json.dumps([float("nan"), 0, 0, 1, 1, 1]), float("inf")))
        s._db.commit()
    (out / "config.json").write_text(json.dumps({"config_hash": "h", "method": "noop"}))


@pytest.mark.parametrize("fmt", ["jsonl", "csv", "parquet"])
def test_export_of_non_finite_numbers_is_valid(tmp_path, fmt):
    out = tmp_path / "run"
    _old_row_with_nan(out)
    target = tmp_path / f"rows.{fmt}"
    if fmt == "parquet":
        pytest.importorskip("pyarrow")
    r = CliRunner().invoke(app, ["export", str(out), "-f", fmt, "-o", str(target)])
    assert r.exit_code == 0, r.output
    if fmt == "jsonl":
        (row,) = [_strict(line) for line in target.read_text().splitlines()]
        assert row["pred_cx"] is None and row["cost_usd"] is None and row["iou"] == 0.0 and not row["acc25"]
    elif fmt == "csv":
        head, line = target.read_text().splitlines()
        cells = dict(zip(head.split(","), line.split(","), strict=True))
        assert cells["pred_cx"] == "" and cells["cost_usd"] == "" and "nan" not in line.lower()
    else:
        import pyarrow.parquet as pq

        row = pq.read_table(target).to_pylist()[0]
        assert row["pred_cx"] is None and row["cost_usd"] is None


def test_json_outputs_are_strict(tmp_path):
    out = tmp_path / "run"
    _old_row_with_nan(out)
    r = CliRunner().invoke(app, ["report", str(out), "--json"])
    assert r.exit_code == 0, r.output
    _strict(r.stdout)
