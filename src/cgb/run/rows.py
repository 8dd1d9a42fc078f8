"""``ResultRow``: one sample's result, typed; the results store's columns are generated from it.

Every row is built here: ``ResultRow.begin`` when an episode starts (key,
identity, worker), ``describe`` with its sample's fields, and ``failed`` for a
sample whose worker could not return a row (a dead process, a lost node, an
episode given up past its budget) or whose row could not be stored. Rows travel
between processes and reach ``on_row`` callbacks as plain dicts (``to_dict``:
every column, plus ``abort`` when the failure stops the run), and the store
decodes them back into dicts of the same columns.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

from cgb.benchmark.record import Sample
from cgb.perception.questions import Usage
from cgb.run.identity import row_identity
from cgb.run.measures import usage_measures


def _col(sql: str | None, default: Any = None) -> Any:
    """A field of ``ResultRow`` with its SQL column type (None: not stored)."""
    return field(default=default, metadata={"sql": sql})


@dataclass
class ResultRow:
    """One (sample, method, perception, config) result: the columns of ``RUN/results.sqlite``.

    JSON columns hold lists and dicts; booleans are stored as 0/1.
    """

    sample_id: str = _col("TEXT NOT NULL", "?")
    method: str = _col("TEXT NOT NULL", "?")
    perception: str = _col("TEXT NOT NULL", "unknown")
    """The perception's name (``cgb.perception.config``); ``unknown`` until the worker has built it."""
    config_hash: str = _col("TEXT NOT NULL", "")
    status: str = _col("TEXT NOT NULL", "failed")
    """``ok`` | ``failed``."""
    scene_id: str | None = _col("TEXT")
    current_scan: str | None = _col("TEXT")
    previous_scan: str | None = _col("TEXT")
    relation: str | None = _col("TEXT")
    coarse_type: str | None = _col("TEXT")
    unique_target: bool | None = _col("INTEGER")
    target_label: str | None = _col("TEXT")
    target_status: str | None = _col("TEXT")
    anchor_status: str | None = _col("TEXT")
    """Aggregated: static unless an anchor changed (``anchor_group``)."""
    anchor_statuses: list[str] | None = _col("TEXT")
    """JSON list, one status per anchor."""
    pred_box: list[float] | None = _col("TEXT")
    """JSON [cx, cy, cz, sx, sy, sz] in metres, or NULL for no answer."""
    gt_box: list[float] | None = _col("TEXT")
    iou: float | None = _col("REAL")
    actions: int | None = _col("INTEGER")
    trans_s: float | None = _col("REAL")
    rot_s: float | None = _col("REAL")
    total_s: float | None = _col("REAL")
    trans3d_s: float | None = _col("REAL")
    """Translation time with 3D distance (the authors' code variant), seconds."""
    trajectory: list[list[float]] | None = _col("TEXT")
    """JSON list of 4x4 row-major poses, start pose first."""
    trace: dict[str, Any] | None = _col("TEXT")
    """JSON ``Trace.to_dict()``."""
    modules: dict[str, Any] | None = _col("TEXT")
    """JSON module outcomes {module: true|false|null} (``cgb.run.measures.diagnose``)."""
    timings: dict[str, float] | None = _col("TEXT")
    """JSON {phase: seconds}."""
    vlm_calls: int | None = _col("INTEGER")
    prompt_tokens: int | None = _col("INTEGER")
    completion_tokens: int | None = _col("INTEGER")
    cost_usd: float | None = _col("REAL")
    error: str | None = _col("TEXT")
    traceback: str | None = _col("TEXT")
    worker: str | None = _col("TEXT")
    started: float | None = _col("REAL")
    """Unix seconds."""
    finished: float | None = _col("REAL")
    # What the row's result depends on beyond its config (cgb.run.identity); NULL in older stores.
    bench_hash: str | None = _col("TEXT")
    method_version: str | None = _col("TEXT")
    """Digest of the user's method file, or ``cgb <code version>``."""
    code_version: str | None = _col("TEXT")
    """cgb version + git commit of the process that ran the sample."""
    packages: dict[str, str] | None = _col("TEXT")
    """JSON {distribution: version}."""
    allow_mixed: bool | None = _col("INTEGER")
    """The run was allowed to add to a folder of another identity."""
    abort: str | None = _col(None)
    """Not stored: a failure every later sample would share (a refused API key); stops the run."""

    @classmethod
    def begin(cls, task: Any, *, worker: str | None = None) -> ResultRow:
        """A row for ``task`` (a ``cgb.run.tasks.Task``) before anything is known of its episode."""
        return cls(sample_id=str(task.sample.get("sample_id", "?")), method=task.method,
                   config_hash=task.config_hash, worker=worker, started=time.time(),
                   **row_identity(task.identity))

    def describe(self, s: Sample) -> ResultRow:
        """The sample's own fields (scene, scans, relation, target, anchors, ground-truth box)."""
        self.sample_id, self.scene_id, self.current_scan = s.sample_id, s.scene_id, s.current_scan
        self.previous_scan, self.relation, self.coarse_type = s.previous_scan, s.relation, s.coarse_type
        self.unique_target, self.target_label, self.target_status = s.unique, s.target_label, s.target_status
        self.anchor_status, self.anchor_statuses = anchor_group(s.anchor_status), list(s.anchor_status)
        self.gt_box = s.gt_box.to_list()
        return self

    def set_usage(self, u: Usage) -> ResultRow:
        """The VLM calls, tokens and USD of the episode."""
        return self.set(usage_measures(u))

    def set(self, values: Mapping[str, Any]) -> ResultRow:
        """Fields from a mapping of measures (``cgb.run.measures``); unknown names are an error."""
        for k, v in values.items():
            if k not in _NAMES:
                raise KeyError(f"ResultRow has no field {k!r}")
            setattr(self, k, v)
        return self

    @classmethod
    def failed(cls, task: Any, error: str, tb: str = "", usage: Usage | None = None) -> ResultRow:
        """A failed row for a task whose worker could not return one, with the usage known so far."""
        row = cls(sample_id=str(task.sample.get("sample_id", "?")), method=task.method,
                  config_hash=task.config_hash, status="failed", iou=0.0, error=error, traceback=tb,
                  actions=0, trans_s=0.0, rot_s=0.0, total_s=0.0, finished=time.time(),
                  **row_identity(task.identity))
        try:
            row.describe(Sample.from_dict(task.sample))
        except Exception:  # a malformed sample still gets its failure recorded
            pass
        return row if usage is None else row.set_usage(usage)

    @classmethod
    def unstorable(cls, row: Mapping[str, Any], error: str) -> ResultRow:
        """The failed row stored in place of ``row``, which could not be stored: its key, sample
        fields, worker, times and identity, and why."""
        keep = {k: row.get(k) for k in STORED_ON_FAILURE if row.get(k) is not None}
        out = cls(**keep, status="failed", iou=0.0, error=f"could not store the result row: {error}")
        out.perception = out.perception or "unknown"
        return out

    def to_dict(self) -> dict[str, Any]:
        """Every column (``abort`` too when set): what workers send and ``ResultStore.put`` takes."""
        out = {k: getattr(self, k) for k in COLUMNS}
        if self.abort is not None:
            out["abort"] = self.abort
        return out


_NAMES = frozenset(f.name for f in fields(ResultRow))
COLUMNS: dict[str, str] = {f.name: f.metadata["sql"] for f in fields(ResultRow) if f.metadata["sql"]}
"""Column name -> SQL type of the results table, in ``ResultRow``'s order."""
IDENTITY_COLUMNS = ("bench_hash", "method_version", "code_version", "packages", "allow_mixed")
STORED_ON_FAILURE = ("sample_id", "method", "perception", "config_hash", "scene_id", "current_scan",
                     "previous_scan", "relation", "coarse_type", "unique_target", "target_label",
                     "target_status", "anchor_status", "worker", "started", "finished", *IDENTITY_COLUMNS)
"""What a row that could not be stored keeps in the failed row stored instead."""


def row_iou(row: Mapping[str, Any]) -> float:
    """IoU of a row; 0 for a failed sample, a missing prediction or a stored value that is no IoU
    (not a finite number in [0, 1]: a row of a store written before scores were checked)."""
    if row.get("status", "ok") != "ok":
        return 0.0
    try:
        v = float(row.get("iou") or 0.0)
    except (TypeError, ValueError):
        return 0.0
    return v if 0.0 <= v <= 1.0 else 0.0  # NaN fails both comparisons


def anchor_group(status: Any) -> str:
    """One change label for a sample's anchors: ``static`` if all are static, else the first change."""
    if isinstance(status, str):
        return status or "static"
    changed = [s for s in (status or []) if s != "static"]
    return changed[0] if changed else "static"


def failure_text(e: BaseException) -> str:
    """The ``error`` of a failed row: ``Type: message``; what ``SystemExit`` and ``KeyboardInterrupt``
    inside an episode mean (they end that sample, not the run)."""
    if isinstance(e, SystemExit):
        return (f"SystemExit: sys.exit({e.code!r}) was called inside the episode (by the method's code); "
                "a method must return a Prediction, so this sample failed and the run goes on")
    if isinstance(e, KeyboardInterrupt):
        return ("KeyboardInterrupt: raised inside the episode (by the method's code, not a Ctrl-C of the "
                "run, which stops the run); this sample failed and the run goes on")
    return f"{type(e).__name__}: {e}"
