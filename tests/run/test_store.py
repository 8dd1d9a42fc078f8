from __future__ import annotations

import sqlite3

import pytest

from cgb.run.store import ResultStore, StoreError, read_rows
from tests.faults import foreign_store


def _row(sid, status="ok", perception="p1", iou=0.5):
    return {"sample_id": sid, "method": "m", "perception": perception, "config_hash": "h",
            "status": status, "iou": iou, "pred_box": [0, 0, 0, 1, 1, 1], "trajectory": [[[1.0]]],
            "unique": True, "unique_target": True, "trace": {"events": []}, "error": None}


def test_put_is_idempotent_and_failed_rows_are_replaced(tmp_path):
    path = tmp_path / "results.sqlite"
    with ResultStore(path) as s:
        assert s.put(_row("a"))
        assert not s.put(_row("a", iou=0.9))  # an ok row is never overwritten
        assert s.put(_row("b", status="failed", perception="unknown", iou=0.0))
        assert s.completed("m", "h") == {"a"}
        assert s.put(_row("b", status="failed", perception="unknown", iou=0.0))  # failed again
        assert s.put(_row("b"))  # the retry succeeds under the real perception name
        assert not s.put(_row("b", status="failed", perception="unknown"))  # ok wins
        assert len(s) == 2
        rows = s.rows()
        assert [r["sample_id"] for r in rows] == ["a", "b"]
        assert rows[0]["iou"] == 0.5 and rows[0]["pred_box"] == [0, 0, 0, 1, 1, 1]
        assert rows[0]["unique"] is True and rows[0]["trajectory"] == [[[1.0]]]
        assert s.groups() == [("m", "p1", "h")]
    # Rows survive reopening; the run folder form works too.
    assert len(read_rows([tmp_path])) == 2
    db = sqlite3.connect(path)
    assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"


def test_bad_rows_rejected(tmp_path):
    with ResultStore(tmp_path / "r.sqlite") as s:
        with pytest.raises(ValueError, match="sample_id"):
            s.put({"method": "m", "perception": "p", "config_hash": "h", "status": "ok"})
        with pytest.raises(ValueError, match="unknown column"):
            s.rows(nope=1)
    with pytest.raises(FileNotFoundError):
        read_rows([tmp_path / "missing"])


def test_numpy_values_in_rows_are_stored(tmp_path):
    import numpy as np

    from cgb.geometry import Box3D

    row = _row("a", iou=np.float32(0.5))
    row["trace"] = {"events": [{"module": "x", "score": np.float32(0.25), "ids": np.arange(3),
                                "box": Box3D((0, 0, 0), (1, 1, 1)), "set": {1}}]}
    row["actions"] = np.int64(4)
    with ResultStore(tmp_path / "r.sqlite") as s:
        assert s.put(row)
        got = s.rows()[0]
    assert got["iou"] == 0.5 and got["actions"] == 4
    ev = got["trace"]["events"][0]
    assert ev["score"] == 0.25 and ev["ids"] == [0, 1, 2] and ev["box"] == [0, 0, 0, 1, 1, 1]


def _foreign(tmp_path, schema: str, *rows) -> str:
    return str(foreign_store(tmp_path / "results.sqlite", schema, *rows))


def test_a_store_of_another_schema_is_named_not_read(tmp_path):
    path = _foreign(tmp_path, "CREATE TABLE results (a, b)", (1, 2))
    for readonly in (True, False):  # a report, and a run into that folder (which must not add our columns)
        with pytest.raises(StoreError, match=r"table 'results' is not a cgb results table: no column\(s\) "
                                             r"sample_id, method, perception, config_hash, status \(it has a, b\)"):
            ResultStore(path, readonly=readonly)
    assert [r[1] for r in sqlite3.connect(path).execute("PRAGMA table_info(results)")] == ["a", "b"]


def test_a_database_without_our_table(tmp_path):
    path = _foreign(tmp_path, "CREATE TABLE other (x)")
    with pytest.raises(StoreError, match=r"not a cgb results store: no table 'results' \(tables: other\)"):
        ResultStore(path, readonly=True)


KEY_COLS = "sample_id, method, perception, config_hash, status"


@pytest.mark.parametrize("column,value,says", [
    ("iou", "x", "column 'iou' holds 'x', not a number"),
    ("actions", b"\0", "column 'actions' holds \"b'\\\\x00'\", not a number"),
    ("pred_box", "{", "column 'pred_box' holds '{', not JSON"),
    ("pred_box", '["a", 2, 3, 1, 1, 1]', "column 'pred_box' holds \"['a', 2, 3, 1, 1, 1]\", not a box"),
    ("trace", "[1]", "column 'trace' holds '[1]', not a JSON object"),
    ("relation", 7, "column 'relation' holds '7', not text"),
])
def test_values_of_the_wrong_type_name_the_row_and_column(tmp_path, column, value, says):
    path = _foreign(tmp_path, f"CREATE TABLE results ({KEY_COLS}, {column})", ("s1", "m", "p", "h", "ok", value))
    with ResultStore(path, readonly=True) as s, pytest.raises(StoreError) as e:
        s.rows()
    assert str(e.value).startswith(f"{path}: row of sample 's1': {says}"), str(e.value)


def test_cli_report_and_export_on_a_foreign_store_are_one_line(tmp_path):
    from typer.testing import CliRunner

    from cgb.cli import app

    _foreign(tmp_path, f"CREATE TABLE results ({KEY_COLS}, iou)", ("s1", "m", "p", "h", "ok", "high"))
    for cmd in (["report", str(tmp_path), "--no-plots"], ["export", str(tmp_path), "-o", "-"]):
        r = CliRunner().invoke(app, cmd)
        assert r.exit_code == 2, r.output
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and "column 'iou' holds 'high', not a number" in lines[0], r.output


def test_every_json_column_has_a_known_shape():
    from cgb.run import store

    assert set(store.JSON_COLUMNS) == set(store._JSON_SHAPES)
