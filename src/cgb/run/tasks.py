"""The per-sample task: ``run_one(task) -> row``, the same function for every executor.

A task names the benchmark root, one sample, the method with its options and
the perception config; ``run_one`` loads what it needs through a per-process
cache (scenes, memory stores and one renderer per scan, so a worker that gets
many samples of one scene loads it once), builds the perception with the
labels of S_c and S_p (the evaluator knows them; the method never sees them),
runs the method in a ``GroundingEnv``, scores it and returns a row for
``ResultStore``. Any exception inside becomes a ``failed`` row with its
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
import functools
import hashlib
import importlib
import json
import os
import socket
import threading
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cgb import limits
from cgb.benchmark.build import CATEGORIES_FILE
from cgb.benchmark.record import Sample
from cgb.env.cost import trajectory_cost
from cgb.env.environment import GroundingEnv
from cgb.env.sealed import seal_perception
from cgb.geometry import Intrinsics
from cgb.methods.factory import make_method
from cgb.perception.openai_vlm import warn_once
from cgb.perception.ratelimit import open_bucket
from cgb.run.identity import row_identity
from cgb.run.measures import anchor_group, answer_box, diagnose, frame_lookup, iou_of
from cgb.run.worker_cache import WorkerCache, load_scene  # noqa: F401 (re-exported)
from cgb.scenes.categories import CategoryTable

DEFAULT_PERCEPTION_FACTORY = "cgb.perception.factory:build_perception"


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


def sample_seed(seed: int, sample_id: str) -> int:
    """A stable per-sample seed (independent of Python's hash randomisation)."""
    h = hashlib.sha256(f"{seed}:{sample_id}".encode()).digest()
    return int.from_bytes(h[:4], "little")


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


def import_object(spec: str) -> Any:
    """``package.module:name`` -> the object."""
    module, _, name = spec.rpartition(":")
    if not module:
        raise ValueError(f"expected 'module:name', got {spec!r}")
    return getattr(importlib.import_module(module), name)


_CACHE = WorkerCache()


def _meta(s: Sample) -> dict[str, Any]:
    return {
        "sample_id": s.sample_id,
        "scene_id": s.scene_id,
        "current_scan": s.current_scan,
        "previous_scan": s.previous_scan,
        "relation": s.relation,
        "coarse_type": s.coarse_type,
        "unique": s.unique,
        "unique_target": s.unique,
        "target_label": s.target_label,
        "target_status": s.target_status,
        "anchor_status": anchor_group(s.anchor_status),
        "anchor_statuses": list(s.anchor_status),
        "gt_box": s.gt_box.to_list(),
    }


def _labels(history: Any, *scan_ids: str, table: Any = None) -> dict[str, dict[int, str]]:
    """Category of every object, by the benchmark's own table when it was built with ``--categories``."""
    def cat(o: Any) -> str:
        return table.category_of(o.label) if table is not None else o.category

    return {sid: {oid: cat(o) for oid, o in history.scan(sid).objects.items()} for sid in scan_ids}


@functools.lru_cache(maxsize=8)
def _bench_table(bench: str) -> Any:
    """``BENCH/categories.tsv`` (written by ``cgb build --categories``) as a table, else None."""
    path = Path(bench) / CATEGORIES_FILE
    return CategoryTable.read(path) if path.is_file() else None


class MeteredVLM:
    """Forwards to a VLM, timing every ``ask`` and summing the usage of its answers (thread-safe)."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.name = inner.name
        self.seconds = 0.0
        self.calls = self.prompt_tokens = self.completion_tokens = 0
        self.cost_usd = 0.0
        self._lock = threading.Lock()

    def ask(self, question: Any) -> Any:
        t0 = time.perf_counter()
        try:
            answer = self.inner.ask(question)
        finally:
            with self._lock:
                self.seconds += time.perf_counter() - t0
        u = getattr(answer, "usage", None)
        with self._lock:
            self.calls += u.calls if u is not None else 1
            if u is not None:
                self.prompt_tokens += u.prompt_tokens
                self.completion_tokens += u.completion_tokens
                self.cost_usd += u.cost_usd
        return answer

    def unanswered(self) -> tuple[int, int, float]:
        """(prompt, completion tokens, USD) the backend was billed for replies that gave no answer."""
        u = getattr(self.inner, "unanswered", None)
        if u is None:
            return 0, 0, 0.0
        return int(u.prompt_tokens), int(u.completion_tokens), float(u.cost_usd)

    def usage(self) -> dict[str, Any]:
        """Row fields for every call made so far (answered or billed)."""
        p, c, usd = self.unanswered()
        with self._lock:
            return {"vlm_calls": self.calls, "prompt_tokens": self.prompt_tokens + p,
                    "completion_tokens": self.completion_tokens + c, "cost_usd": self.cost_usd + usd}

    def info(self) -> dict[str, Any]:
        """What the backend reports about how it answered (``OpenAIVLM``: the response formats
        it sent, why it fell back to a less constrained one); empty for backends without it."""
        out: dict[str, Any] = {}
        formats = getattr(self.inner, "response_formats", None)
        if formats:
            out["response_formats"] = dict(formats)
        note = getattr(self.inner, "format_note", None)
        if note:
            out["format_note"] = str(note)
        return out

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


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
    timings: dict[str, float] = {}
    row: dict[str, Any] = {
        "sample_id": str(task.sample.get("sample_id", "?")),
        "method": task.method,
        "perception": "unknown",  # until the worker has built it
        "config_hash": task.config_hash,
        "worker": f"{socket.gethostname()}:{os.getpid()}",
        "started": t0,
        **row_identity(task.identity),
    }
    env: GroundingEnv | None = None
    meter: MeteredVLM | None = None
    try:
        sample = Sample.from_dict(task.sample, where=f"{task.bench}/samples.jsonl")
        row.update(_meta(sample))
        tl = time.perf_counter()
        history = cache.scene(cache.scene_root(task.bench), sample.scene_id)
        current = history.scan(sample.current_scan)
        labels = _labels(history, sample.current_scan, sample.previous_scan, table=_bench_table(str(task.bench)))
        sequence = cache.store(task.bench, sample.current_scan, required=False)

        def memory() -> Any:  # opened when the method first reads memory
            return cache.store(task.bench, sample.previous_scan)

        if task.render_size is not None:
            intr = Intrinsics.scannet().scaled(*task.render_size)
        else:
            intr = (sequence if sequence is not None else memory()).intrinsics
        timings["load_s"] = time.perf_counter() - tl

        tp = time.perf_counter()
        factory = import_object(task.perception_factory)
        perception = factory(task.perception, labels=labels, seed=sample_seed(task.seed, sample.sample_id))
        row["perception"] = perception.name
        meter = live["vlm"] = MeteredVLM(perception.vlm)
        perception.vlm = meter
        # The method gets stand-ins: nothing behind them (the oracle's label map) is in its reach.
        method = make_method(task.method, seal_perception(perception), dict(task.method_options))
        timings["setup_s"] = time.perf_counter() - tp

        env = GroundingEnv(
            sample,
            memory=memory,
            renderer=lambda: lease(current, intr),
            sequence=sequence,
            budget=task.budget,
            intrinsics=intr,
        )
        tm = time.perf_counter()
        prediction = method.run(env)
        timings["method_s"] = time.perf_counter() - tm
        box = answer_box(prediction, env.submitted)  # a fresh Box3D of the numbers (InvalidAnswer)
        trace = prediction.trace
        p, c, usd = meter.unanswered()  # billed replies that never became an answer
        row.update(
            status="ok",
            pred_box=None if box is None else box.to_list(),
            iou=iou_of(box, sample.gt_box),
            trace=trace.to_dict(),
            vlm_calls=trace.vlm_calls,
            prompt_tokens=trace.prompt_tokens + p,
            completion_tokens=trace.completion_tokens + c,
            cost_usd=trace.cost_usd + usd,
        )
        if info := meter.info():
            row["trace"]["vlm"] = info  # e.g. {"response_formats": {"json_object": 2}, "format_note": ...}
        row["modules"] = _diagnose(sample, row["trace"], row["iou"], env, memory)
    except (Exception, KeyboardInterrupt, SystemExit) as e:  # the sample fails, the run goes on
        if not isinstance(e, Exception) and threading.current_thread() is threading.main_thread():
            raise  # a Ctrl-C (signals arrive in the main thread only) or an exit of the program itself
        row.update(status="failed", iou=0.0, error=failure_text(e), traceback=traceback.format_exc())
        if meter is not None:  # what the calls made before the failure cost
            row.update(meter.usage())
        if getattr(e, "fatal", False):
            row["abort"] = str(e)
    if meter is not None:
        timings["vlm_s"] = meter.seconds
        if getattr(meter.inner, "rate_wait_s", 0.0):
            timings["vlm_rate_wait_s"] = float(meter.inner.rate_wait_s)  # part of vlm_s
    if env is not None:
        traj = env.trajectory
        row.update(env.cost.to_dict())
        row["trans3d_s"] = trajectory_cost(traj[0], traj[1:], horizontal=False).trans_s
        row["trajectory"] = [p.to_list() for p in traj]
    else:
        row.update(actions=0, trans_s=0.0, rot_s=0.0, total_s=0.0, trans3d_s=0.0, trajectory=[])
    row["finished"] = time.time()
    timings["total_s"] = row["finished"] - t0
    row["timings"] = timings
    return row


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


def _diagnose(sample: Sample, trace: dict[str, Any], iou: float, env: GroundingEnv, memory: Any) -> Any:
    try:
        return diagnose(sample, trace, frame_lookup(sample, env, memory), iou)
    except Exception as e:  # diagnostics must never fail a finished sample
        return {"error": f"{type(e).__name__}: {e}"}


def failure_row(task: Task, error: str, tb: str = "") -> dict[str, Any]:
    """A failed row for a task whose worker could not return one (a dead process, a lost node)."""
    row: dict[str, Any] = {
        "sample_id": str(task.sample.get("sample_id", "?")),
        "method": task.method,
        "perception": "unknown",
        "config_hash": task.config_hash,
        "status": "failed",
        "iou": 0.0,
        "error": error,
        "traceback": tb,
        "actions": 0,
        "trans_s": 0.0,
        "rot_s": 0.0,
        "total_s": 0.0,
        "finished": time.time(),
        **row_identity(task.identity),
    }
    try:
        row.update(_meta(Sample.from_dict(task.sample)))
    except Exception:  # a malformed sample still gets its failure recorded
        pass
    return row
