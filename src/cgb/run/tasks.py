"""The per-sample task: ``run_one(task) -> row``, the same function for every executor.

A task names the benchmark root, one sample, the method with its options and
the perception config; ``run_one`` opens the episode (``cgb.run.episode``,
through a per-process cache of scenes, memory stores and renderers, so a
worker that gets many samples of one scene loads it once), runs the method in
its ``GroundingEnv``, measures it (``cgb.run.measures``) and returns a row
(``cgb.run.rows.ResultRow``) for ``ResultStore``. Any exception inside becomes a ``failed`` row with its
message and traceback, ``SystemExit`` and ``KeyboardInterrupt`` too when the episode
runs off the main thread (as every executor runs it): a Ctrl-C of the run arrives in
the main thread only, so one raised in an episode is the method's and fails its sample.

The episode runs under the task's limits (``cgb.limits``: request
timeout, sample deadline). The VLM is wrapped in a ``MeteredVLM`` that times
every call and sums its usage, so a failed row still records what the calls it
made cost, and ``timings["vlm_s"]`` says how long the episode waited on the VLM.
A failure that dooms every later sample too (a refused API key) marks the row
with ``abort`` (not stored), which stops the run.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import socket
import threading
import time
import traceback
from dataclasses import dataclass, field
from typing import Any

from cgb import limits
from cgb.benchmark.record import Sample
from cgb.env.environment import GroundingEnv
from cgb.env.sealed import seal_perception
from cgb.methods.factory import make_method
from cgb.perception.openai_vlm import warn_once
from cgb.perception.ratelimit import open_bucket
from cgb.run.episode import DEFAULT_PERCEPTION_FACTORY, MeteredVLM, open_episode
from cgb.run.measures import measure_answer, measure_costs
from cgb.run.rows import ResultRow, failure_text
from cgb.run.worker_cache import WorkerCache


@dataclass(frozen=True)
class Task:
    """Everything one sample's evaluation needs; picklable, sent to workers."""

    bench: str
    """Benchmark root (``manifest.json``, ``samples.jsonl``, ``memory/``)."""
    sample: dict[str, Any]
    """The sample as a JSON dict (``Sample.to_json``)."""
    method: str
    """Method name or ``module:Class`` (``cgb.methods.factory``)."""
    method_options: dict[str, Any] = field(default_factory=dict)
    """Keyword options of the method."""
    perception: Any = None
    """Perception config (``cgb.perception.factory.PerceptionConfig``) passed to the factory."""
    perception_factory: str = DEFAULT_PERCEPTION_FACTORY
    """``module:function`` with signature ``(cfg, *, labels, seed) -> Perception``."""
    config_hash: str = ""
    """Hash of the result-changing config (``config_hash``)."""
    seed: int = 0
    """Run seed; the perception gets ``sample_seed(seed, sample_id)``."""
    budget: int | None = None
    """Observation budget per episode (None = unlimited)."""
    render_size: tuple[int, int] | None = None
    """(width, height) of observations; None = the resolution of the benchmark's frames."""
    request_timeout: float | None = None
    """Seconds per VLM request (None = the backend's own); does not change results."""
    sample_timeout: float | None = None
    """Wall-clock budget of the episode in seconds (None = none); does not change results."""
    rate: Any = None
    """The run's client-side VLM rate limit (``cgb.perception.ratelimit.RateLimit``), shared by every
    worker; does not change results."""
    identity: dict[str, Any] = field(default_factory=dict)
    """The run's benchmark hash, method version and --allow-mixed (``cgb.run.identity``), for the row."""


def config_dict(obj: Any) -> Any:
    """A JSON-able view of a config (dataclass, mapping or plain value)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return config_dict(dataclasses.asdict(obj))
    if isinstance(obj, dict):
        return {str(k): config_dict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [config_dict(v) for v in obj]
    if hasattr(obj, "to_dict"):
        return config_dict(obj.to_dict())
    return obj


def config_hash(method: str, method_options: dict[str, Any], perception: Any, **extra: Any) -> str:
    """12 hex digits over everything that changes a result (not workers or executor)."""
    payload = {
        "method": method,
        "method_options": config_dict(method_options),
        "perception": config_dict(perception),
        **{k: config_dict(v) for k, v in extra.items()},
    }
    text = json.dumps(payload, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


_CACHE = WorkerCache()


def run_one(task: Task, cache: WorkerCache | None = None, live: dict[str, Any] | None = None) -> dict[str, Any]:
    """Evaluate one sample; never raises for a failure of the sample (returns a failed row).

    ``live``, when given, receives the episode's ``MeteredVLM`` under ``"vlm"`` as soon as it
    exists (an executor that gives up on a hung episode records its usage from there).
    """
    cache = cache or _CACHE
    with limits.limited(request_timeout=task.request_timeout, sample_timeout=task.sample_timeout,
                        rate=_bucket(task.rate)), cache.renderer_lease() as lease:
        return _run(task, cache, lease, {} if live is None else live)


def _bucket(rate: Any) -> Any:
    """The buckets of the run's rate limit, opened once per process; None without one.

    A bucket file that cannot be opened is reported once; the episode goes on unlimited (its
    429s are still retried with backoff) rather than failing.
    """
    if rate is None:
        return None
    try:
        return open_bucket(rate)
    except Exception as exc:  # sqlite3.Error, OSError, a Ray actor that is gone
        warn_once(f"rate:{rate}", "VLM rate limit unusable (%s); requests go on without it", exc)
        return None


def _run(task: Task, cache: WorkerCache, lease: Any, live: dict[str, Any]) -> dict[str, Any]:
    t0 = time.time()
    row = ResultRow.begin(task, worker=f"{socket.gethostname()}:{os.getpid()}")
    timings: dict[str, float] = {}
    env: GroundingEnv | None = None
    meter: MeteredVLM | None = None
    try:
        sample = Sample.from_dict(task.sample, where=f"{task.bench}/samples.jsonl")
        row.describe(sample)
        env, ev = open_episode(task.bench, sample, task.perception, size=task.render_size, seed=task.seed,
                               budget=task.budget, cache=cache, renderer=lease, factory=task.perception_factory)
        timings.update(ev.timings)
        row.perception = ev.perception.name
        meter = live["vlm"] = ev.meter
        tp = time.perf_counter()
        # The method gets stand-ins: nothing behind them (the oracle's label map) is in its reach.
        method = make_method(task.method, seal_perception(ev.perception), dict(task.method_options))
        timings["setup_s"] += time.perf_counter() - tp
        tm = time.perf_counter()
        prediction = method.run(env)
        timings["method_s"] = time.perf_counter() - tm
        row.set(measure_answer(env, ev, prediction))
        row.status = "ok"
    except (Exception, KeyboardInterrupt, SystemExit) as e:  # the sample fails, the run goes on
        if not isinstance(e, Exception) and threading.current_thread() is threading.main_thread():
            raise  # a Ctrl-C (signals arrive in the main thread only) or an exit of the program itself
        row.status, row.iou, row.error, row.traceback = "failed", 0.0, failure_text(e), traceback.format_exc()
        if meter is not None:  # what the calls made before the failure cost
            row.set_usage(meter.usage())
        if getattr(e, "fatal", False):
            row.abort = str(e)
    if meter is not None:
        timings["vlm_s"] = meter.seconds
        if getattr(meter.inner, "rate_wait_s", 0.0):
            timings["vlm_rate_wait_s"] = float(meter.inner.rate_wait_s)  # part of vlm_s
    row.set(measure_costs(env))
    row.finished = time.time()
    timings["total_s"] = row.finished - t0
    row.timings = timings
    return row.to_dict()
