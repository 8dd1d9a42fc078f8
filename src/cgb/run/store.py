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
import math
import sqlite3
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

from cgb.run.rows import COLUMNS, IDENTITY_COLUMNS  # noqa: F401 (IDENTITY_COLUMNS re-exported)

KEY = ("sample_id", "method", "perception", "config_hash")
JSON_COLUMNS = ("anchor_statuses", "pred_box", "gt_box", "trajectory", "trace", "modules", "timings", "packages")
NUMBER_COLUMNS = tuple(k for k, t in COLUMNS.items() if t in ("REAL", "INTEGER"))


class StoreError(ValueError):
    """The results store cannot be opened, read or written (the message names the file)."""


class ResultStore:
    """Results of runs under one SQLite file (``RUN/results.sqlite``).

    ``readonly`` (reports): never writes, so a run folder on a read-only
    mount or of another user can be read. Any SQLite failure (not a database,
    disk full, read-only folder) is a ``StoreError`` naming the file.
    """

    def __init__(self, path: str | Path, *, readonly: bool = False) -> None:
        self.path = Path(path)
        try:
            self._db = self._open_readonly() if readonly else self._open()
        except sqlite3.Error as e:
            raise StoreError(f"{self.path}: cannot open the results store ({e})") from None
        self._db.row_factory = sqlite3.Row

    def _open(self) -> sqlite3.Connection:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        db = sqlite3.connect(str(self.path), timeout=30.0)
        try:
            db.execute("PRAGMA journal_mode=WAL")
            db.execute("PRAGMA synchronous=NORMAL")
            cols = ", ".join(f"{k} {t}" for k, t in COLUMNS.items())
            db.execute(f"CREATE TABLE IF NOT EXISTS results ({cols}, UNIQUE ({', '.join(KEY)}))")
            # A store written by an older version lacks newer columns: add them (NULL for old rows).
            have = self._check_schema(db)
            for k, t in COLUMNS.items():
                if k not in have:
                    db.execute(f"ALTER TABLE results ADD COLUMN {k} {t.replace('NOT NULL', '')}")
            db.commit()
        except BaseException:
            db.close()
            raise
        return db

    def _open_readonly(self) -> sqlite3.Connection:
        from urllib.parse import quote

        if not self.path.is_file():
            raise StoreError(f"{self.path}: no results store")
        uri = "file:" + quote(str(self.path.resolve()))
        try:
            db = sqlite3.connect(uri + "?mode=ro", uri=True, timeout=30.0)
            self._check_schema(db)
            return db
        except sqlite3.OperationalError as e:
            # WAL mode needs a -shm file beside the store: in a read-only folder without one,
            # read the file as immutable, which is exact only when no write-ahead log is pending.
            wal = Path(str(self.path) + "-wal")
            if "unable to open" not in str(e) or (wal.is_file() and wal.stat().st_size > 0):
                raise
        db = sqlite3.connect(uri + "?immutable=1", uri=True)
        self._check_schema(db)
        return db

    def _check_schema(self, db: sqlite3.Connection) -> set[str]:
        """The columns of table ``results``; ``StoreError`` when it is missing or not ours (a foreign schema)."""
        have = {r[1] for r in db.execute("PRAGMA table_info(results)")}
        if not have:
            tables = [r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")]
            db.close()
            raise StoreError(f"{self.path}: not a cgb results store: no table 'results' "
                             f"(tables: {', '.join(tables[:8]) or 'none'})")
        missing = [k for k in (*KEY, "status") if k not in have]
        if missing:
            db.close()
            raise StoreError(f"{self.path}: table 'results' is not a cgb results table: no column(s) "
                             f"{', '.join(missing)} (it has {', '.join(sorted(have)[:8])})")
        return have

    # -- writing ------------------------------------------------------------
    def put(self, row: Mapping[str, Any]) -> bool:
        """Insert ``row`` and commit; returns False when an ``ok`` row with its key already exists."""
        missing = [k for k in (*KEY, "status") if row.get(k) in (None, "")]
        if missing:
            raise ValueError(f"{self.path}: row lacks key field(s) {missing}")
        values = {k: _encode(k, row.get(k)) for k in COLUMNS}
        bad = [k for k in (*NUMBER_COLUMNS, "pred_box", "gt_box") if not _finite(row.get(k))]
        if bad and row["status"] == "ok":  # a score or a cost that is not a number is no result
            raise ValueError(f"sample {row['sample_id']}: non-finite number(s) in {', '.join(bad)}")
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
        try:
            with self._db:
                ok = self._db.execute(f"SELECT 1 FROM results WHERE {same} AND status = 'ok'", ids)
                if ok.fetchone() is not None:
                    return False
                if row["status"] == "ok":
                    self._db.execute(f"DELETE FROM results WHERE {same} AND perception != ?",
                                     [*ids, row["perception"]])
                cur = self._db.execute(sql, list(values.values()))
        except sqlite3.Error as e:  # disk full, folder made read-only, file damaged
            raise StoreError(f"{self.path}: cannot store the row of sample {row['sample_id']} ({e})") from None
        return cur.rowcount > 0

    # -- reading --------------------------------------------------------------
    def _read(self, sql: str, args: list[Any] | tuple = ()) -> list[sqlite3.Row]:
        try:
            return self._db.execute(sql, args).fetchall()
        except sqlite3.Error as e:  # e.g. "database disk image is malformed"
            raise StoreError(f"{self.path}: cannot read the results store ({e})") from None

    def completed(self, method: str, config_hash: str, perception: str | None = None) -> set[str]:
        """Sample ids with an ``ok`` row for this method / perception / config (resume skips them)."""
        sql = "SELECT sample_id FROM results WHERE status = 'ok' AND method = ? AND config_hash = ?"
        args: list[Any] = [method, config_hash]
        if perception is not None:
            sql += " AND perception = ?"
            args.append(perception)
        return {r[0] for r in self._read(sql, args)}

    def rows(self, **where: Any) -> list[dict[str, Any]]:
        """All rows (decoded), optionally filtered by column equality, ordered by sample id."""
        bad = [k for k in where if k not in COLUMNS]
        if bad:
            raise ValueError(f"{self.path}: unknown column(s) {bad}")
        sql = "SELECT * FROM results"
        if where:
            sql += " WHERE " + " AND ".join(f"{k} = ?" for k in where)
        sql += " ORDER BY method, perception, config_hash, sample_id"
        return [_decode(dict(r), self.path) for r in self._read(sql, list(where.values()))]

    def groups(self) -> list[tuple[str, str, str]]:
        """Distinct (method, perception, config_hash) held."""
        sql = "SELECT DISTINCT method, perception, config_hash FROM results ORDER BY 1, 2, 3"
        return [tuple(r) for r in self._read(sql)]

    def __len__(self) -> int:
        return int(self._read("SELECT COUNT(*) FROM results")[0][0])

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


def finite_json(v: Any) -> Any:
    """``v`` with every non-finite float (NaN, inf) replaced by None: what JSON can hold."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: finite_json(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [finite_json(x) for x in v]
    return v


def dumps(v: Any, default: Any = jsonable, **kw: Any) -> str:
    """Strict JSON text of ``v`` (numpy values made Python, non-finite floats null, never a bare NaN)."""
    return json.dumps(finite_json(json.loads(json.dumps(v, default=default))), allow_nan=False, **kw)


def _finite(v: Any) -> bool:
    """No NaN or infinity in ``v`` (a number, or a list of them); None and text count as finite."""
    if isinstance(v, (list, tuple)):
        return all(_finite(x) for x in v)
    try:
        return v is None or isinstance(v, str) or math.isfinite(v)
    except TypeError:
        return True


def _encode(k: str, v: Any) -> Any:
    if k in JSON_COLUMNS:
        return None if v is None else dumps(v)
    if hasattr(v, "item") and not isinstance(v, (str, bytes)):  # numpy scalar
        return v.item()
    if isinstance(v, bool):
        return int(v)
    return v


def _is_box(v: Any) -> bool:
    return isinstance(v, list) and len(v) == 6 and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                       for x in v)


_JSON_SHAPES: dict[str, tuple[str, Any]] = {
    "pred_box": ("a box [cx, cy, cz, sx, sy, sz]", _is_box), "gt_box": ("a box [cx, cy, cz, sx, sy, sz]", _is_box),
    "anchor_statuses": ("a JSON list", lambda v: isinstance(v, list)),
    "trajectory": ("a JSON list of poses", lambda v: isinstance(v, list)),
    "trace": ("a JSON object", lambda v: isinstance(v, dict)),
    "modules": ("a JSON object", lambda v: isinstance(v, dict)),
    "timings": ("a JSON object", lambda v: isinstance(v, dict)),
    "packages": ("a JSON object", lambda v: isinstance(v, dict)),
}
"""What each JSON column holds (a value of another shape is a foreign or hand-edited store)."""


def _decode(row: dict[str, Any], path: Path) -> dict[str, Any]:
    """A stored row as Python values; ``StoreError`` naming the file, sample and column when a value is not
    of its column's type (a store of a foreign schema, or edited by hand)."""

    def bad(k: str, what: str) -> StoreError:
        return StoreError(f"{path}: row of sample {str(row.get('sample_id'))[:80]!r}: column '{k}' holds "
                          f"{str(row[k])[:40]!r}, not {what}")

    for k, v in row.items():
        t = COLUMNS.get(k, "")
        if v is None:
            if t.endswith("NOT NULL"):
                raise bad(k, "a value (the column may not be empty)")
        elif k in JSON_COLUMNS:
            try:
                row[k] = json.loads(v)
            except (TypeError, ValueError, RecursionError):
                raise bad(k, "JSON") from None
            shape = _JSON_SHAPES[k]
            if row[k] is not None and not shape[1](row[k]):
                raise bad(k, shape[0])
        elif t.startswith(("REAL", "INTEGER")):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise bad(k, "a number")
        elif t.startswith("TEXT") and not isinstance(v, str):
            raise bad(k, "text")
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
        with ResultStore(p, readonly=True) as s:
            out.extend(s.rows())
    return out
