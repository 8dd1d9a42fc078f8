"""Where a result comes from: benchmark path and hash, code version, config hash, perception, date.

``run_provenance(cfg)`` is recorded in ``config.json`` when a run starts;
``report_provenance(runs)`` turns the runs of a report back into lines, and
``mixed_benchmarks(runs)`` says when they were not all run on one benchmark.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

BENCH_FILES = ("manifest.json", "samples.jsonl")
"""The files whose bytes define a benchmark's hash (its build settings and its test samples)."""

VOLATILE_MANIFEST_KEYS = ("seconds",)
"""``manifest.json`` fields that say how a build went, not what it built: left out of the hash, so
that rebuilding the same benchmark (``cgb demo`` each time) keeps its hash and its runs resume."""


def _defining_bytes(name: str, data: bytes) -> bytes:
    """The bytes of a benchmark file that define it (the manifest without its timing)."""
    if name != "manifest.json":
        return data
    try:
        manifest = json.loads(data)
    except ValueError:
        return data
    if not isinstance(manifest, dict):
        return data
    return json.dumps({k: v for k, v in manifest.items() if k not in VOLATILE_MANIFEST_KEYS},
                      sort_keys=True).encode()


def bench_hash(bench: str | Path) -> str:
    """12 hex digits over ``manifest.json`` and ``samples.jsonl`` ('' when neither exists)."""
    h = hashlib.sha256()
    found = False
    for name in BENCH_FILES:
        p = Path(bench) / name
        if p.is_file():
            found = True
            h.update(name.encode() + b"\0" + _defining_bytes(name, p.read_bytes()) + b"\0")
    return h.hexdigest()[:12] if found else ""


def describe_method(cfg: Any) -> tuple[str, str]:
    """(name, title) of a run's method, built once as a worker would; falls back to the spec."""
    from cgb.eval.names import method_name, method_title

    try:
        from cgb.eval.preflight import build_test_perception, check_method

        perception = build_test_perception(cfg.perception, cfg.perception_factory)
        name = check_method(cfg.method, cfg.method_options, perception)
        from cgb.methods.factory import resolve_method_class

        title = getattr(resolve_method_class(cfg.method), "title", None)
    except Exception:  # provenance never stops a run; preflight reports real problems
        return method_name(cfg.method), method_title(method_name(cfg.method), cfg.method)
    return name, str(title) if isinstance(title, str) and title else method_title(name, cfg.method)


def run_provenance(cfg: Any) -> dict[str, Any]:
    """What ``config.json`` records about where the run's results come from (not part of its hash)."""
    name, title = describe_method(cfg)
    return {
        "bench_hash": bench_hash(cfg.bench),
        "method_name": name,
        "method_title": title,
        "written_at": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
    }


def _date_range(rows: Sequence[dict[str, Any]]) -> str:
    times = [float(r[k]) for r in rows for k in ("started", "finished") if r.get(k)]
    if not times:
        return "?"
    lo, hi = (time.strftime("%Y-%m-%d %H:%M", time.gmtime(t)) for t in (min(times), max(times)))
    return lo if lo == hi else f"{lo} .. {hi[11:] if hi[:10] == lo[:10] else hi} UTC"


def report_provenance(runs: Sequence[Any], items: Sequence[Any] = ()) -> list[str]:
    """One line per run: folder, benchmark (path, hash), code version, config hash, perception, dates."""
    lines = []
    for run in runs:
        c = run.config
        perceptions = sorted({it.perception for it in items if it.run == run.path}) or \
            sorted({str(r.get("perception")) for r in run.rows if r.get("perception") not in (None, "unknown")})
        from cgb.eval.identity import mixed_rows

        mixed = mixed_rows(run.rows)
        lines.append(
            f"{run.path}: benchmark {c.get('bench', '?')} (hash {c.get('bench_hash') or '?'}), "
            f"code {c.get('code_version', '?')}, config {c.get('config_hash', '?')}, "
            f"perception {', '.join(perceptions) or '?'}, run {_date_range(run.rows)}"
            + (f"; MIXED: {mixed}" if mixed else "")
        )
    return lines


def mixed_benchmarks(runs: Sequence[Any]) -> str | None:
    """A warning when the runs were made on different benchmarks (by hash, else by path)."""
    keys = {}
    for run in runs:
        c = run.config
        keys.setdefault(c.get("bench_hash") or c.get("bench") or "?", []).append(str(run.path))
    if len(keys) < 2:
        return None
    parts = "; ".join(f"{k}: {', '.join(v)}" for k, v in keys.items())
    return f"these runs were made on {len(keys)} different benchmarks ({parts}); their numbers do not compare"
