"""The resumable evaluation run: samples -> tasks -> executor -> ``RUN/results.sqlite``.

``run(cfg)`` reads the benchmark's samples, drops those with an ``ok`` row
for this method and config hash (resume; ``failed`` rows are retried), writes
the resolved config to ``RUN/config.json`` and stores each row the moment it
arrives. Interrupting (Ctrl-C, or SIGTERM) loses no stored row; re-running
continues. A row marked ``abort`` (a refused API key: every later sample would
fail the same way) is stored and stops the run at once (``RunAborted``).
"""

from __future__ import annotations

import hashlib
import json
import random
import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cgb.benchmark.record import Sample
from cgb.benchmark.samples import read_samples as _read
from cgb.perception.ratelimit import RateLimit
from cgb.run import identity
from cgb.run.executors import Executor, make_executor
from cgb.run.identity import code_version  # noqa: F401 (re-exported: runner.code_version)
from cgb.run.provenance import run_provenance
from cgb.run.rows import ResultRow, row_iou
from cgb.run.store import ResultStore, StoreError, dumps
from cgb.run.tasks import DEFAULT_PERCEPTION_FACTORY, Task, config_dict, config_hash
from cgb.run.worker_cache import WorkerCache
from cgb.scenes.errors import atomic_write, clean_stale_temps


@dataclass
class RunConfig:
    """A run of one method (with one perception config) over a benchmark."""

    bench: Path
    """Benchmark root."""
    out: Path
    """Run root: ``results.sqlite``, ``config.json``, ``report/``."""
    method: str
    """Method name or ``module:Class``."""
    method_options: dict[str, Any] = field(default_factory=dict)
    perception: Any = None
    """Perception config for the factory."""
    perception_factory: str = DEFAULT_PERCEPTION_FACTORY
    seed: int = 0
    workers: int = 2
    """Worker processes (0 = run inline in this process)."""
    executor: str = "local"
    """``local`` or ``ray``."""
    ray_address: str | None = None
    limit: int | None = None
    """Run at most this many samples (the first ones in file order)."""
    samples: list[str] | None = None
    """Only these sample ids."""
    subset: int | None = None
    """Run a random subset of this many samples (``draw_subset``: stable for a benchmark and
    ``subset_seed``), as the paper's 50-sample experiments."""
    subset_seed: int | None = None
    """Seed of the subset draw (None = ``seed``)."""
    budget: int | None = None
    """Observation budget per episode."""
    render_size: tuple[int, int] | None = None
    """Observation resolution (width, height); None = the benchmark frames' own."""
    concurrency: int = 1
    """Episodes in flight per worker process (threads around the VLM calls)."""
    sample_timeout: float | None = None
    """Wall-clock budget per sample in seconds (None = none); an overrun sample is recorded failed."""
    request_timeout: float | None = None
    """Seconds per VLM request (None = the backend's own timeout)."""
    rpm: float | None = None
    """VLM requests per minute for the whole run, all workers and threads together (None = no limit)."""
    tpm: float | None = None
    """VLM tokens (prompt + completion) per minute for the whole run (None = no limit)."""
    gpus_per_worker: float = 0.0
    """GPUs each Ray actor declares (the Ray executor; local workers see every GPU)."""
    allow_mixed: bool = False
    """Add to a run folder holding results of another benchmark, method version or code version
    (``cgb.run.identity``; recorded in ``config.json`` and in every row) instead of refusing."""

    @property
    def hash(self) -> str:
        # The VLM response cache location does not change answers: leave it out of the hash.
        perception = config_dict(self.perception)
        if isinstance(perception, dict):
            perception = {k: v for k, v in perception.items() if k != "cache"}
        return config_hash(
            self.method, self.method_options, perception,
            seed=self.seed, budget=self.budget, render_size=self.render_size,
            perception_factory=self.perception_factory,
        )

    @property
    def subset_seed_used(self) -> int:
        return self.seed if self.subset_seed is None else int(self.subset_seed)

    def resolved(self) -> dict[str, Any]:
        """What ``config.json`` holds."""
        return {
            "config_hash": self.hash,
            "bench": str(Path(self.bench).resolve()),
            "method": self.method,
            "method_options": config_dict(self.method_options),
            "perception": config_dict(self.perception),
            "perception_name": getattr(self.perception, "name", None),
            "perception_factory": self.perception_factory,
            "seed": self.seed,
            "budget": self.budget,
            "render_size": list(self.render_size) if self.render_size else None,
            "executor": self.executor,
            "workers": self.workers,
            "concurrency": self.concurrency,
            "sample_timeout": self.sample_timeout,
            "request_timeout": self.request_timeout,
            "rpm": self.rpm,
            "tpm": self.tpm,
            "gpus_per_worker": self.gpus_per_worker,
            "limit": self.limit,
            "samples": self.samples,
            "subset": None if self.subset is None else {"n": self.subset, "seed": self.subset_seed_used},
            "code_version": identity.code_version(),
            "allow_mixed": self.allow_mixed,
        }


@dataclass
class RunOutcome:
    """What a run did."""

    selected: int = 0
    """Samples selected by --limit / --samples."""
    skipped: int = 0
    """Already completed (resume)."""
    done: int = 0
    """Rows stored in this run."""
    failed: int = 0
    interrupted: bool = False
    stopped: bool = False
    """``on_row`` asked to stop (``cgb run --fail-fast``); the rest stays to do on a re-run."""
    seconds: float = 0.0


class RunAborted(RuntimeError):
    """A sample failed in a way every other sample would (a refused API key); the run stopped."""

    def __init__(self, message: str, outcome: RunOutcome) -> None:
        super().__init__(message)
        self.outcome = outcome


def read_samples(bench: Path) -> list[Sample]:
    """``BENCH/samples.jsonl``; a bad line raises ``RecordError`` naming the file and line."""
    path = Path(bench) / "samples.jsonl"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no samples file")

    samples = list(_read(path))
    if not samples:  # a run of nothing would "succeed"; an empty file is a broken build or a bad edit
        raise ValueError(f"{path}: no samples (the file is empty)")
    return samples


def draw_subset(samples: list[Sample], n: int, seed: int) -> list[Sample]:
    """``n`` samples drawn at random, in file order; the same for the same sample ids and seed.

    The draw depends only on the sorted sample ids and the seed, so it is stable for a
    benchmark whatever its file order or the Python version.
    """
    if n < 1:
        raise ValueError(f"subset must be >= 1, got {n}")
    if n > len(samples):
        raise ValueError(f"subset of {n} asked, but the selection holds {len(samples)} samples")
    ids = sorted(s.sample_id for s in samples)
    key = hashlib.sha256("\n".join(ids).encode()).hexdigest()[:16]
    chosen = set(random.Random(f"subset|{seed}|{key}").sample(ids, n))
    return [s for s in samples if s.sample_id in chosen]


def subset_digest(samples: list[Sample]) -> str:
    """12 hex digits naming a set of sample ids (what a report compares runs' subsets by)."""
    return hashlib.sha256("\n".join(sorted(s.sample_id for s in samples)).encode()).hexdigest()[:12]


def select(samples: list[Sample], ids: list[str] | None, limit: int | None, subset: int | None = None,
           subset_seed: int = 0) -> list[Sample]:
    """The samples a run takes: ``ids`` (in file order), then a random ``subset``, then ``limit``."""
    if ids is not None:
        known = {s.sample_id for s in samples}
        unknown = [i for i in ids if i not in known]
        if unknown:
            raise KeyError(f"unknown sample id(s): {', '.join(unknown[:5])}")
        wanted = set(ids)
        samples = [s for s in samples if s.sample_id in wanted]
    if subset is not None:
        samples = draw_subset(samples, subset, subset_seed)
    if limit is not None and limit < 0:
        raise ValueError(f"limit must be >= 0, got {limit}")
    return samples[:limit] if limit is not None else samples


def write_config(cfg: RunConfig, selected: list[Sample] | None = None) -> dict[str, Any]:
    """Write ``RUN/config.json`` and return what it holds; refuse a run folder that holds another
    config, or results of another benchmark, method version or code version (``MixedRun``, unless
    ``cfg.allow_mixed``: then the earlier identities are kept in its ``mixed`` list)."""
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    clean_stale_temps(out)  # a config.json or export a kill -9 left half written
    path = out / "config.json"
    # Provenance and identity are not part of the config hash: a mixed folder still resumes.
    new = {**cfg.resolved(), **run_provenance(cfg), **identity.run_identity(cfg.method)}
    old: dict[str, Any] = {}
    if path.is_file():
        try:
            old = json.loads(path.read_text())
        except json.JSONDecodeError:
            old = {}
        old = old if isinstance(old, dict) else {}
        if old.get("config_hash") not in (None, new["config_hash"]):
            raise ValueError(
                f"{path}: the run folder holds config {old.get('config_hash')} "
                f"(method {old.get('method')!r}), not {new['config_hash']}; use another --out"
            )
    if cfg.subset is not None and selected is not None:  # which samples the draw gave, by digest
        new["subset"] = {**new["subset"], "ids": subset_digest(selected)}
    new["mixed"] = identity.mixed_history(old, identity.check_identity(path, old, new, cfg.allow_mixed))
    new["code_versions"] = identity.code_history(old, new)
    atomic_write(path, dumps(new, default=str, indent=2, sort_keys=True))
    return new


RATE_FILE = "vlm-rate.sqlite"
"""The run folder's rate-limit buckets (``--rpm`` / ``--tpm``), shared by its worker processes."""


def rate_limit(cfg: RunConfig) -> Any:
    """The run's ``RateLimit`` (buckets in ``RUN/vlm-rate.sqlite``), or None without ``--rpm``/``--tpm``."""
    if cfg.rpm is None and cfg.tpm is None:
        return None

    return RateLimit(cfg.rpm, cfg.tpm, path=str((Path(cfg.out) / RATE_FILE).resolve()))


def make_tasks(cfg: RunConfig, samples: list[Sample], resolved: dict[str, Any] | None = None) -> list[Task]:
    """One task per sample; ``resolved`` (``write_config``'s) gives the identity every row records."""
    h = cfg.hash
    bench = str(Path(cfg.bench).resolve())
    rate = rate_limit(cfg)
    resolved = resolved or {}
    ident = {"bench_hash": resolved.get("bench_hash"), "method_version": resolved.get("method_version"),
             "allow_mixed": cfg.allow_mixed}
    return [
        Task(
            bench=bench, sample=json.loads(s.to_json()), method=cfg.method,
            method_options=dict(cfg.method_options), perception=cfg.perception,
            perception_factory=cfg.perception_factory, config_hash=h, seed=cfg.seed,
            budget=cfg.budget, render_size=cfg.render_size,
            request_timeout=cfg.request_timeout, sample_timeout=cfg.sample_timeout, rate=rate,
            identity=ident,
        )
        # Grouped by scene, so each worker meets one scene many times in a row (its cache keeps it).
        for s in sorted(samples, key=lambda s: (s.scene_id, s.current_scan, s.previous_scan))
    ]


def run(cfg: RunConfig, *, executor: Executor | None = None, progress: bool = True,
        on_row: Callable[[dict[str, Any]], bool | None] | None = None) -> RunOutcome:
    """Evaluate ``cfg.method`` on the selected samples, resuming a previous run in ``cfg.out``.

    ``on_row(row)`` sees every stored row as it arrives (the CLI prints the
    first failure there); returning False stops the run (``outcome.stopped``).
    """
    t0 = time.time()
    samples = select(read_samples(Path(cfg.bench)), cfg.samples, cfg.limit, cfg.subset, cfg.subset_seed_used)
    root = WorkerCache().scene_root(str(Path(cfg.bench).resolve()))
    if not root.is_dir():  # fail once here rather than once per sample in the workers
        raise FileNotFoundError(f"{Path(cfg.bench) / 'manifest.json'}: scene root {root} not found")
    resolved = write_config(cfg, samples)
    outcome = RunOutcome(selected=len(samples))
    with ResultStore(Path(cfg.out) / "results.sqlite") as store:
        done = store.completed(cfg.method, cfg.hash)
        todo = [s for s in samples if s.sample_id not in done]
        outcome.skipped = len(samples) - len(todo)
        if not todo:
            outcome.seconds = time.time() - t0
            return outcome
        executor = executor or make_executor(cfg.executor, cfg.workers, address=cfg.ray_address,
                                             concurrency=cfg.concurrency, gpus_per_worker=cfg.gpus_per_worker)
        bar = _progress(len(todo), progress)
        hits = actions = 0.0
        rows = executor.run(make_tasks(cfg, todo, resolved))
        abort: str | None = None
        try:
            with _sigterm_as_interrupt():
                for row in rows:
                    row = _store(store, row)
                    outcome.done += 1
                    outcome.failed += row.get("status") != "ok"
                    stop = on_row is not None and on_row(row) is False
                    if row.get("abort"):
                        abort = str(row["abort"])
                        break
                    hits += row_iou(row) >= 0.25
                    actions += float(row.get("actions") or 0)
                    if bar is not None:
                        bar.update(1)
                        bar.set_postfix(acc25=f"{100 * hits / outcome.done:.1f}%",
                                        C_a=f"{actions / outcome.done:.2f}", failed=outcome.failed)
                    if stop:
                        outcome.stopped = True
                        break
        except KeyboardInterrupt:
            outcome.interrupted = True
        finally:
            close = getattr(rows, "close", None)
            if close is not None:  # stops the workers at once, even when interrupted between rows
                close()
            if bar is not None:
                bar.close()
    outcome.seconds = time.time() - t0
    if abort is not None:
        raise RunAborted(f"{abort} (run stopped; {outcome.done} stored, re-run to resume)", outcome)
    return outcome


@contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM stops the run like Ctrl-C: workers stopped, every stored row kept."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _store(store: ResultStore, row: dict[str, Any]) -> dict[str, Any]:
    """Store a row; a row that cannot be stored becomes a failed row saying why. Returns the row stored."""
    try:
        store.put(row)
        return row
    except StoreError:
        raise  # the store itself failed (disk full, read-only): no row can be stored, stop
    except (TypeError, ValueError, OverflowError) as e:
        failed = ResultRow.unstorable(row, str(e)).to_dict()
        store.put(failed)
        return failed


def _progress(total: int, enabled: bool) -> Any:
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="sample", dynamic_ncols=True)
