"""``ResultRow``: the results table's columns come from it, and every failed row is built by it."""

from __future__ import annotations

import dataclasses
import sqlite3

import pytest

from cgb.run.rows import COLUMNS, ResultRow, failure_text
from cgb.run.store import ResultStore
from cgb.run.tasks import Task


def _task(sample: dict) -> Task:
    return Task(bench="", sample=sample, method="noop", config_hash="abc", identity={"bench_hash": "b1"})


def test_the_table_has_the_rows_fields(tmp_path):
    with ResultStore(tmp_path / "results.sqlite"):
        pass
    db = sqlite3.connect(tmp_path / "results.sqlite")
    table = [(r[1], r[2], bool(r[3])) for r in db.execute("PRAGMA table_info(results)")]
    fields = [f for f in dataclasses.fields(ResultRow) if f.metadata["sql"]]
    assert [(f.name, f.metadata["sql"].replace(" NOT NULL", ""), "NOT NULL" in f.metadata["sql"]) for f in fields] \
        == table
    assert list(COLUMNS) == [f.name for f in fields] and "abort" not in COLUMNS


def test_a_failed_row_keeps_what_is_known(tmp_path):
    from tests.run.benchfix import make_bench

    bench = make_bench(tmp_path / "b")
    sample = dict(__import__("json").loads((bench / "samples.jsonl").read_text().splitlines()[0]))
    from cgb.perception.questions import Usage

    row = ResultRow.failed(_task(sample), "boom", usage=Usage(prompt_tokens=5, calls=2)).to_dict()
    assert set(row) == set(COLUMNS)
    assert (row["status"], row["iou"], row["error"], row["actions"], row["vlm_calls"], row["prompt_tokens"]) == \
        ("failed", 0.0, "boom", 0, 2, 5)
    assert row["scene_id"] and row["relation"] == "closest" and row["bench_hash"] == "b1"
    bad = ResultRow.failed(_task({"sample_id": "x"}), "malformed sample").to_dict()  # no sample fields: still a row
    assert bad["sample_id"] == "x" and bad["scene_id"] is None and bad["perception"] == "unknown"
    with ResultStore(tmp_path / "results.sqlite") as store:
        assert store.put(row) and store.put(bad)
        assert {r["sample_id"] for r in store.rows()} == {row["sample_id"], "x"}


def test_rows_that_cannot_be_stored_and_unknown_fields():
    kept = ResultRow.unstorable({"sample_id": "s", "method": "m", "perception": "", "config_hash": "h",
                                 "relation": "closest", "trace": object()}, "not JSON").to_dict()
    assert kept["perception"] == "unknown" and kept["relation"] == "closest" and kept["trace"] is None
    assert kept["error"] == "could not store the result row: not JSON"
    with pytest.raises(KeyError, match="no field 'acc25'"):
        ResultRow().set({"acc25": True})
    row = ResultRow(abort="refused key").to_dict()
    assert row["abort"] == "refused key"
    assert "abort" not in ResultRow().to_dict()
    assert failure_text(SystemExit(3)).startswith("SystemExit: sys.exit(3)")
