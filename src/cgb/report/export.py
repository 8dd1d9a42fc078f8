"""Per-sample export of a run: one flat row per sample, as CSV, JSON Lines or Parquet.

``flat_rows(run)`` turns the store's rows into flat records a spreadsheet or
``pandas.DataFrame`` reads directly: the sample's facts, the method's short
and full name, the perception and config hash, the parsed boxes (centre and
size in metres, one column each), IoU and hits, the costs (actions and
seconds, per sample), VLM usage, one ``module_<name>`` column per module
outcome of the diagnostics (true / false / empty), and for a failed sample
its status, error kind, where it was raised and its message. Parquet needs
``pyarrow`` (``pip install -e .[parquet]``). ``write`` writes a file;
``write_stream`` CSV or JSON Lines to an open stream (``cgb export --out -``).
"""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from pathlib import Path
from typing import IO, Any

from cgb.csvsafe import safe_row
from cgb.report.types import RunData
from cgb.run.names import method_name, method_title
from cgb.run.preflight import failure_kind, failure_where
from cgb.run.rows import row_iou
from cgb.run.store import finite_json
from cgb.scenes.errors import atomic_open, clean_stale_temps

FORMATS = ("csv", "jsonl", "parquet")
PARQUET_HINT = "pip install -e .[parquet]  (or: pip install pyarrow)"
_BOX = ("cx", "cy", "cz", "sx", "sy", "sz")
_KEEP = ("sample_id", "method", "perception", "config_hash", "status", "scene_id", "current_scan",
         "previous_scan", "relation", "coarse_type", "target_label", "target_status", "anchor_status",
         "actions", "trans_s", "rot_s", "total_s", "trans3d_s", "vlm_calls", "prompt_tokens",
         "completion_tokens", "cost_usd")


class ExportError(ValueError):
    """An export that cannot be written (unknown format, missing optional package)."""


#: A run folder's own files: the results store with SQLite's side files, and the run's config.
RUN_FILES = ("results.sqlite", "results.sqlite-wal", "results.sqlite-shm", "results.sqlite-journal",
             "config.json")


def check_not_run_file(target: Path, runs: Sequence[Path]) -> None:
    """Refuse (``ExportError``) an export target that is one of the exported runs' own files
    (by path, through symlinks, or as a hard link of it)."""
    where = Path(target).resolve()
    for run in runs:
        folder = Path(run) if Path(run).is_dir() else Path(run).parent
        for name in RUN_FILES:
            own = folder / name
            same = own.resolve() == where
            if not same and own.exists() and where.exists():
                same = own.samefile(where)
            if same:
                raise ExportError(f"--out {target}: is {folder}'s own {name}; writing there would destroy the "
                                  "run; give another file name")


def _box(prefix: str, value: Any) -> dict[str, float | None]:
    vals = list(value) if isinstance(value, (list, tuple)) and len(value) == 6 else [None] * 6
    return {f"{prefix}_{k}": (None if v is None else float(v)) for k, v in zip(_BOX, vals, strict=True)}


def flat_rows(run: RunData, modules: Sequence[str] | None = None) -> list[dict[str, Any]]:
    """One flat dict per stored row of ``run`` (columns in a stable order, the same for every row)."""
    names = sorted({m for r in run.rows for m in (r.get("modules") or {}) if m != "error"}) \
        if modules is None else list(modules)
    out = []
    for r in run.rows:
        cfg = run.config if r.get("config_hash") == run.config.get("config_hash") else {}
        name = method_name(r["method"], cfg)
        iou = row_iou(r)
        d: dict[str, Any] = {k: r.get(k) for k in _KEEP[:4]}
        d.update(name=name, title=method_title(name, r["method"], cfg), run=str(run.path))
        d.update({k: r.get(k) for k in _KEEP[4:13]})
        d["unique"] = None if r.get("unique_target") is None else bool(r.get("unique_target"))
        d.update(iou=iou, acc25=iou >= 0.25, acc50=iou >= 0.5)
        d.update(_box("pred", r.get("pred_box")))
        d.update(_box("gt", r.get("gt_box")))
        d.update({k: r.get(k) for k in _KEEP[13:]})
        mods = r.get("modules") if isinstance(r.get("modules"), dict) else {}
        d.update({f"module_{m}": mods.get(m) for m in names})
        failed = r.get("status") != "ok"
        d.update(error_kind=failure_kind(r) if failed else None, error_where=failure_where(r) if failed else None,
                 error=r.get("error") if failed else None)
        out.append(d)
    return out


def _cell(v: Any) -> Any:
    return json.dumps(v, allow_nan=False) if isinstance(v, (list, dict)) else ("" if v is None else v)


TEXT_FORMATS = ("csv", "jsonl")
"""The formats ``write_stream`` writes to an open text stream (``cgb export --out -``: stdout)."""


def write_stream(rows: list[dict[str, Any]], f: IO[str], fmt: str) -> None:
    """Write ``rows`` as CSV or JSON Lines to the text stream ``f`` (open with ``newline=""``).

    A non-finite number (NaN, inf: in a store written before scores were checked) is
    written as an empty cell / JSON null, so every line is strict JSON."""
    rows = [finite_json(r) for r in rows]
    if fmt == "jsonl":
        for r in rows:
            f.write(json.dumps(r, sort_keys=False, default=str, allow_nan=False) + "\n")
    elif fmt == "csv":
        w = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else ["sample_id"])
        w.writeheader()
        w.writerows(safe_row({k: _cell(v) for k, v in r.items()}) for r in rows)
    else:
        raise ExportError(f"--format {fmt} is not text; a stream takes {' | '.join(TEXT_FORMATS)}")


def write(rows: list[dict[str, Any]], path: Path, fmt: str) -> Path:
    """Write ``rows`` to ``path`` in ``fmt`` (atomically: ``atomic_open``'s temp file of its own,
    renamed into place, so two exports to one file at once do not write into each other's)."""
    if fmt not in FORMATS:
        raise ExportError(f"--format must be one of {' | '.join(FORMATS)}, got {fmt!r}")
    path = Path(path)
    if fmt == "parquet":
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError:
            raise ExportError(f"--format parquet needs pyarrow: {PARQUET_HINT}") from None
    clean_stale_temps(path.parent)  # what an export killed mid-write left
    try:  # atomic_open makes the folder (like `cgb report --out`) and leaves no temp file on an error
        if fmt == "parquet":
            with atomic_open(path, "wb") as f:
                table = pa.Table.from_pylist([finite_json(r) for r in rows]) if rows else pa.table({"sample_id": []})
                pq.write_table(table, f)
        else:
            with atomic_open(path, "w", newline="", encoding="utf-8") as f:
                write_stream(rows, f, fmt)
    except OSError as e:
        raise ExportError(f"--out {path}: cannot write ({e.strerror or e})") from None
    return path
