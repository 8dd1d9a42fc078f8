from __future__ import annotations

import sqlite3

import pytest

from cgb.eval.store import ResultStore, read_rows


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
