"""``ResultStore``: one SQLite row per (sample, method, perception, config hash).

The config hash covers the perception config, so at most one row per
(sample, method, config hash) is kept; ``perception`` records the name of the
perception that produced the row.

Only the main process writes (workers return row dicts). Each row is
committed as it arrives, in WAL mode, so an interrupted run keeps every
finished row. The UNIQUE key makes a second insert of a finished sample a
no-op; a ``failed`` row is replaced when its retry finishes (resume retries
failures), an ``ok`` row never is.
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

#: Column name -> SQL type. JSON columns hold text; booleans are 0/1.
COLUMNS: dict[str, str] = {
    "sample_id": "TEXT NOT NULL",
    "method": "TEXT NOT NULL",
    "perception": "TEXT NOT NULL",
    "config_hash": "TEXT NOT NULL",
    "status": "TEXT NOT NULL",  # ok | failed
    "scene_id": "TEXT",
    "current_scan": "TEXT",
    "previous_scan": "TEXT",
    "relation": "TEXT",
    "coarse_type": "TEXT",
    "unique_target": "INTEGER",
    "target_label": "TEXT",
    "target_status": "TEXT",
    "anchor_status": "TEXT",  # aggregated: static unless an anchor changed
    "anchor_statuses": "TEXT",  # JSON list, one per anchor
    "pred_box": "TEXT",  # JSON [cx, cy, cz, sx, sy, sz] or NULL
    "gt_box": "TEXT",  # JSON
    "iou": "REAL",
    "actions": "INTEGER",
    "trans_s": "REAL",
    "rot_s": "REAL",
    "total_s": "REAL",
    "trans3d_s": "REAL",  # translation time with 3D distance (the authors' code variant)
    "trajectory": "TEXT",  # JSON list of 4x4 row-major poses, start pose first
    "trace": "TEXT",  # JSON Trace.to_dict()
    "modules": "TEXT",  # JSON module diagnostics {module: true|false|null} (cgb.eval.diagnostics)
    "timings": "TEXT",  # JSON {phase: seconds}
    "vlm_calls": "INTEGER",
    "prompt_tokens": "INTEGER",
    "completion_tokens": "INTEGER",
    "cost_usd": "REAL",
    "error": "TEXT",
    "traceback": "TEXT",
    "worker": "TEXT",
    "started": "REAL",  # unix seconds
    "finished": "REAL",
}
KEY = ("sample_id", "method", "perception", "config_hash")
JSON_COLUMNS = ("anchor_statuses", "pred_box", "gt_box", "trajectory", "trace", "modules", "timings")


class ResultStore:
    """Results of runs under one SQLite file (``RUN/results.sqlite``)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(str(self.path), timeout=30.0)
        self._db.row_factory = sqlite3.Row
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=NORMAL")
        cols = ", ".join(f"{k} {t}" for k, t in COLUMNS.items())
        self._db.execute(f"CREATE TABLE IF NOT EXISTS results ({cols}, UNIQUE ({', '.join(KEY)}))")
        # A store written by an older version lacks newer columns: add them (NULL for old rows).
        have = {r[1] for r in self._db.execute("PRAGMA table_info(results)")}
        for k, t in COLUMNS.items():
            if k not in have:
                self._db.execute(f"ALTER TABLE results ADD COLUMN {k} {t.replace('NOT NULL', '')}")
        self._db.commit()

    # -- writing ------------------------------------------------------------
    def put(self, row: Mapping[str, Any]) -> bool:
        """Insert ``row`` and commit; returns False when an ``ok`` row with its key already exists."""
        missing = [k for k in (*KEY, "status") if row.get(k) in (None, "")]
        if missing:
            raise ValueError(f"{self.path}: row lacks key field(s) {missing}")
        values = {k: _encode(k, row.get(k)) for k in COLUMNS}
        names = ", ".join(values)
        marks = ", ".join("?" for _ in values)
        updates = ", ".join(f"{k} = excluded.{k}" for k in values if k not in KEY)
        sql = (
            f"INSERT INTO results ({names}) VALUES ({marks}) "
            f"ON CONFLICT ({', '.join(KEY)}) DO UPDATE SET {updates} WHERE results.status != 'ok'"
        )
        # The perception name is known only once a worker built it, so a sample that failed
        # early carries a placeholder: match earlier rows on (sample, method, config) alone.
        same = "sample_id = ? AND method = ? AND config_hash = ?"
        ids = [row["sample_id"], row["method"], row["config_hash"]]
        with self._db:
            ok = self._db.execute(f"SELECT 1 FROM results WHERE {same} AND status = 'ok'", ids)
            if ok.fetchone() is not None:
                return False
            if row["status"] == "ok":
                self._db.execute(f"DELETE FROM results WHERE {same} AND perception != ?",
                                 [*ids, row["perception"]])
            cur = self._db.execute(sql, list(values.values()))
        return cur.rowcount > 0

    # -- reading --------------------------------------------------------------
    def completed(self, method: str, config_hash: str, perception: str | None = None) -> set[str]:
        """Sample ids with an ``ok`` row for this method / perception / config (resume skips them)."""
        sql = "SELECT sample_id FROM results WHERE status = 'ok' AND method = ? AND config_hash = ?"
        args: list[Any] = [method, config_hash]
        if perception is not None:
            sql += " AND perception = ?"
            args.append(perception)
        return {r[0] for r in self._db.execute(sql, args)}

    def rows(self, **where: Any) -> list[dict[str, Any]]:
        """All rows (decoded), optionally filtered by column equality, ordered by sample id."""
        bad = [k for k in where if k not in COLUMNS]
        if bad:
            raise ValueError(f"{self.path}: unknown column(s) {bad}")
        sql = "SELECT * FROM results"
        if where:
            sql += " WHERE " + " AND ".join(f"{k} = ?" for k in where)
        sql += " ORDER BY method, perception, config_hash, sample_id"
        return [_decode(dict(r)) for r in self._db.execute(sql, list(where.values()))]

    def groups(self) -> list[tuple[str, str, str]]:
        """Distinct (method, perception, config_hash) held."""
        sql = "SELECT DISTINCT method, perception, config_hash FROM results ORDER BY 1, 2, 3"
        return [tuple(r) for r in self._db.execute(sql)]

    def __len__(self) -> int:
        return int(self._db.execute("SELECT COUNT(*) FROM results").fetchone()[0])

    def __iter__(self) -> Iterator[dict[str, Any]]:
        return iter(self.rows())

    def close(self) -> None:
        self._db.close()

    def __enter__(self) -> ResultStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def jsonable(v: Any) -> Any:
    """``json.dumps`` default: numpy scalars and arrays to Python, anything else to its repr."""
    if hasattr(v, "tolist"):
        return v.tolist()
    if hasattr(v, "item"):
        return v.item()
    if isinstance(v, (set, frozenset, tuple)):
        return list(v)
    if hasattr(v, "to_list"):
        return v.to_list()
    return repr(v)


def _encode(k: str, v: Any) -> Any:
    if k in JSON_COLUMNS:
        return None if v is None else json.dumps(v, default=jsonable)
    if hasattr(v, "item") and not isinstance(v, (str, bytes)):  # numpy scalar
        return v.item()
    if isinstance(v, bool):
        return int(v)
    return v


def _decode(row: dict[str, Any]) -> dict[str, Any]:
    for k in JSON_COLUMNS:
        if row.get(k) is not None:
            row[k] = json.loads(row[k])
    row["unique"] = bool(row.get("unique_target"))
    return row


def read_rows(paths: Iterable[str | Path]) -> list[dict[str, Any]]:
    """Rows of several stores (``results.sqlite`` files or run folders), concatenated."""
    out: list[dict[str, Any]] = []
    for p in paths:
        p = Path(p)
        if p.is_dir():
            p = p / "results.sqlite"
        if not p.is_file():
            raise FileNotFoundError(f"{p}: no results store")
        with ResultStore(p) as s:
            out.extend(s.rows())
    return out
