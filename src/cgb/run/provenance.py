"""Where a result comes from: benchmark path and hash, code version, config hash, perception, date.

``run_provenance(cfg)`` is recorded in ``config.json`` when a run starts;
``report_provenance(runs)`` turns the runs of a report back into lines, and
``mixed_benchmarks(runs)`` says when they were not all run on one benchmark.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from cgb.benchmark.digests import identity
from cgb.methods.factory import resolve_method_class
from cgb.run.identity import mixed_rows
from cgb.run.names import method_name, method_title
from cgb.run.preflight import build_test_perception, check_method


def bench_hash(bench: str | Path) -> str:
    """The benchmark's identity, 12 hex digits ('' for a folder without manifest.json and samples.jsonl).

    For a benchmark built with digests (``cgb.benchmark.digests``) it covers every
    file that defines it, memory frames included, and is checked cheaply first
    (``digests.json`` against the manifest, top-level files re-hashed, memory file
    sizes): a changed benchmark raises ``BenchmarkDamaged`` naming the file. A
    benchmark built before digests gets the older hash over ``manifest.json`` and
    ``samples.jsonl`` (``bench_identity(...).note`` says so).
    """
    return bench_identity(bench).hash


def bench_identity(bench: str | Path, *, check: bool = True) -> Any:
    """``cgb.benchmark.digests.Identity``: the hash, what it covers (``digests`` | ``legacy``) and why."""
    return identity(bench, check=check)


def describe_method(cfg: Any) -> tuple[str, str]:
    """(name, title) of a run's method, built once as a worker would; falls back to the spec."""
    try:
        perception = build_test_perception(cfg.perception, cfg.perception_factory)
        name = check_method(cfg.method, cfg.method_options, perception)
        title = getattr(resolve_method_class(cfg.method), "title", None)
    except Exception:  # provenance never stops a run; preflight reports real problems
        return method_name(cfg.method), method_title(method_name(cfg.method), cfg.method)
    return name, str(title) if isinstance(title, str) and title else method_title(name, cfg.method)


def run_provenance(cfg: Any) -> dict[str, Any]:
    """What ``config.json`` records about where the run's results come from (not part of its hash)."""
    name, title = describe_method(cfg)
    ident = bench_identity(cfg.bench)
    return {
        "bench_hash": ident.hash,
        "bench_hash_covers": ident.covers,
        **bench_scenes(cfg.bench),
        "method_name": name,
        "method_title": title,
        "written_at": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
    }


def bench_scenes(bench: str | Path) -> dict[str, str]:
    """What the benchmark's scenes and samples are: ``bench_realism`` (the root's scan model:
    ``scan``, ``clean``, ``scan*`` with options, ``real``), ``bench_change_status`` (``annotated`` /
    ``geometric``) and ``bench_protocol`` (how samples were drawn: ``cgb``, ``paper``, ``paper
    (targets moved)``, ``queries``); ``?`` for a benchmark built before they were recorded."""
    import json

    try:
        config = json.loads((Path(bench) / "manifest.json").read_text(encoding="utf-8")).get("config") or {}
    except (OSError, ValueError, AttributeError):
        config = {}
    return {"bench_realism": str(config.get("realism", "?")),
            "bench_change_status": str(config.get("change_status", "?")),
            "bench_protocol": str(config.get("protocol", "?"))}


LEGACY_COVERS = " of manifest.json and samples.jsonl only: built before file digests"
"""Said after the hash of a benchmark built before ``digests.json`` existed."""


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

        mixed = mixed_rows(run.rows)
        lines.append(
            f"{run.path}: benchmark {c.get('bench', '?')} (hash {c.get('bench_hash') or '?'}"
            f"{LEGACY_COVERS if c.get('bench_hash_covers') == 'legacy' else ''}"
            f"{_scenes_note(c)}), "
            f"code {c.get('code_version', '?')}, config {c.get('config_hash', '?')}, "
            f"perception {', '.join(perceptions) or '?'}, run {_date_range(run.rows)}"
            + subset_note(c) + (f"; MIXED: {mixed}" if mixed else "")
        )
    return lines


def subset_note(c: dict[str, Any]) -> str:
    """``; subset 50 (seed 3, ids 1a2b3c4d5e6f)`` for a run of ``--subset``, else ''."""
    sub = c.get("subset")
    if not isinstance(sub, dict):
        return ""
    return f"; subset {sub.get('n', '?')} (seed {sub.get('seed', '?')}, ids {sub.get('ids', '?')})"


def _scenes_note(c: dict[str, Any]) -> str:
    realism, status, protocol = c.get("bench_realism"), c.get("bench_change_status"), c.get("bench_protocol")
    if realism in (None, "?") and status in (None, "?"):
        return ""
    return (f"; scenes {realism or '?'}, change status {status or '?'}"
            + (f", protocol {protocol}" if protocol not in (None, "?") else ""))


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
