"""Executors: run ``run_one`` over tasks and yield rows as they finish.

Every executor keeps ``concurrency`` episodes in flight per process
(``cgb.run.episode_runner.EpisodeRunner``: threads around the VLM calls, rendering
serialised per process).

``InlineExecutor`` runs in the calling process (``--workers 0``; debugging and
tests). ``LocalExecutor`` starts ``workers`` processes (``spawn``, so every
worker makes its own GL context and renderer) and talks to each over its own
pair of pipes, so the parent always knows which samples a worker holds. Workers
ignore SIGINT (Ctrl-C is the parent's: it stops them) and exit as soon as the
parent is gone (kill -9 or SIGTERM of ``cgb run``): their task pipe reaches end
of file, and a watchdog thread also polls the parent's pid. A worker that dies
(segfault, OOM kill) is replaced; the samples it held are retried once, each
alone in a worker (so a sample that kills its worker cannot take a retried
sample down with it; workers take no new samples while retries wait), and a
sample lost again is recorded failed ("worker process died"). Each worker leads a
process group of its own, which ends with it: processes a method started and
left running do not outlive the run holding its output pipes (``cgb.run.reaper``;
an inline run ends the children it started).
``RayExecutor`` runs the same ``EpisodeRunner`` in Ray actors (optional extra
``cgb[ray]``), ``concurrency`` episodes per actor, each declaring
``gpus_per_worker`` GPUs, with a local worker's thread settings and the user's
``file.py:Class`` method (and the ``.py`` files beside it) sent along; the
benchmark root must be on a path every node can read, and ``cgb`` installed on
every node.
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import os
import signal
import sys
import tempfile
import threading
import time
import uuid
from collections import deque
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any, Protocol

from cgb.loading import is_file_spec, split_spec
from cgb.perception.ratelimit import BucketActor
from cgb.render.threads import limit_render_threads, render_threads_per_worker
from cgb.run.episode_runner import GRACE_S, EpisodeRunner
from cgb.run.reaper import ChildReaper, end_children, end_group, end_own_group, lead_group
from cgb.run.rows import ResultRow
from cgb.run.tasks import Task

__all__ = [
    "Executor", "InlineExecutor", "LocalExecutor", "RayExecutor", "make_executor", "ray_env_vars",
]

#: Workers dying with nothing in flight this many times in a row: they cannot start at all.
MAX_IDLE_DEATHS = 3


class Executor(Protocol):
    """Runs tasks; yields one row per task, in completion order."""

    workers: int

    def run(self, tasks: Sequence[Task]) -> Iterator[dict[str, Any]]: ...


def _run_with(runner: EpisodeRunner, tasks: Sequence[Task]) -> Iterator[dict[str, Any]]:
    pending = deque(range(len(tasks)))
    while pending or runner.inflight:
        while pending and runner.free:
            i = pending.popleft()
            runner.submit(i, tasks[i])
        for _, row in runner.collect(timeout=1.0):
            yield row


class InlineExecutor:
    """Runs tasks in this process, ``concurrency`` at a time."""

    workers = 0

    def __init__(self, concurrency: int = 1, *, grace: float = GRACE_S) -> None:
        self.concurrency = concurrency
        self.grace = grace

    def run(self, tasks: Sequence[Task]) -> Iterator[dict[str, Any]]:
        with ChildReaper():  # processes the method started and left running end with the run
            yield from _run_with(EpisodeRunner(self.concurrency, grace=self.grace), tasks)


def _watch_parent(parent_pid: int, every: float = 0.5) -> None:
    """Exit this process once its parent is gone (it was re-parented)."""
    while True:
        time.sleep(every)
        if os.getppid() != parent_pid:
            _exit_worker(3)


def _worker_main(tasks_in: Connection, rows_out: Connection, parent_pid: int, concurrency: int,
                 render_threads: int, grace: float) -> None:
    """A worker process: receive (key, task), run up to ``concurrency`` at once, send (key, row)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's business
    lead_group()  # what a method starts joins this worker's group, which ends with the worker
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    limit_render_threads(render_threads)
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True, name="parent-watch").start()
    runner = EpisodeRunner(concurrency, grace=grace)
    stop = threading.Event()

    def receive() -> None:
        while True:
            try:
                msg = tasks_in.recv()
            except (EOFError, OSError):  # the parent died: nobody will read our rows
                _exit_worker(0)
            if msg is None:
                stop.set()
                return
            runner.submit(*msg)

    threading.Thread(target=receive, daemon=True, name="tasks").start()
    while not (stop.is_set() and runner.inflight == 0):
        for key, row in runner.collect(timeout=0.2) if runner.inflight else _idle(stop):
            try:
                rows_out.send((key, row))
            except (BrokenPipeError, EOFError, OSError):
                _exit_worker(0)
            except Exception as e:  # a row that cannot be pickled
                rows_out.send((key, ResultRow.failed(row_task(row), f"result not sendable: {e}").to_dict()))
    end_children()  # what methods started and left running
    os._exit(0)  # episode threads given up on must not keep the process alive


def _exit_worker(code: int) -> None:
    """The parent is gone: end what the methods started (children, and this worker's group, itself
    included), then exit."""
    end_children()
    end_own_group()
    os._exit(code)


def _idle(stop: threading.Event) -> list:
    stop.wait(0.05)
    return []


def row_task(row: dict[str, Any]) -> Task:
    """A stand-in task carrying a row's key fields (for ``ResultRow.failed``)."""
    return Task(bench="", sample={"sample_id": row.get("sample_id", "?")}, method=str(row.get("method", "?")),
                config_hash=str(row.get("config_hash", "")))


class _Lanes:
    """Pending task indices as one contiguous block per worker, taken from its front.

    Tasks come grouped by scene, so each worker meets few scenes and memories: their
    first use (scene mesh, renderer, free-space map, the oracle's memory evidence)
    is paid once per run, not once per worker, and a worker's renderers are not
    evicted by episodes of other scenes. A worker whose block is used up takes from
    the back of the longest other block, where its owner would arrive last.
    """

    def __init__(self, n: int, lanes: int) -> None:
        size = -(-n // max(1, lanes))
        self._lanes = [deque(range(k * size, min(n, (k + 1) * size))) for k in range(max(1, lanes))]

    def __len__(self) -> int:
        return sum(len(lane) for lane in self._lanes)

    def take(self, k: int) -> int | None:
        """The next task for worker ``k`` (None when nothing is left)."""
        own = self._lanes[k % len(self._lanes)]
        if own:
            return own.popleft()
        longest = max(self._lanes, key=len)
        return longest.pop() if longest else None

    def put_back(self, k: int, i: int) -> None:
        """Task ``i`` goes first again, in worker ``k``'s block."""
        self._lanes[k % len(self._lanes)].appendleft(i)


@dataclass
class _Worker:
    proc: Any
    tasks: Connection
    rows: Connection
    inflight: dict[int, bool] = field(default_factory=dict)
    """Task index -> whether it is a retry."""

    @property
    def retrying(self) -> bool:
        return any(self.inflight.values())


class LocalExecutor:
    """Worker processes on this machine, ``concurrency`` episodes each; a dead worker is replaced."""

    def __init__(self, workers: int = 2, *, concurrency: int = 1, start_method: str = "spawn",
                 retries: int = 1, grace: float = GRACE_S) -> None:
        if workers < 1:
            raise ValueError(f"LocalExecutor: workers must be >= 1, got {workers}")
        if concurrency < 1:
            raise ValueError(f"LocalExecutor: concurrency must be >= 1, got {concurrency}")
        self.workers = workers
        self.concurrency = concurrency
        self.start_method = start_method
        self.retries = retries
        """How often a sample lost with a dead worker is run again."""
        self.grace = grace
        self.restarts = 0
        """How many workers died and were replaced."""

    def _spawn(self, ctx: Any) -> _Worker:
        task_r, task_w = ctx.Pipe(duplex=False)
        row_r, row_w = ctx.Pipe(duplex=False)
        proc = ctx.Process(
            target=_worker_main, daemon=True, name="cgb-worker",
            args=(task_r, row_w, os.getpid(), self.concurrency, render_threads_per_worker(self.workers),
                  self.grace),
        )
        proc.start()
        task_r.close()  # the child's ends: closing ours lets each side see the other's death
        row_w.close()
        return _Worker(proc, task_w, row_r)

    def run(self, tasks: Sequence[Task]) -> Iterator[dict[str, Any]]:
        ctx = mp.get_context(self.start_method)
        pending = _Lanes(len(tasks), min(self.workers, len(tasks)))
        retry: deque[int] = deque()
        losses = [0] * len(tasks)
        idle_deaths = 0
        pool: list[_Worker] = []
        try:
            pool = [self._spawn(ctx) for _ in range(min(self.workers, len(tasks)))]
            while pending or retry or any(w.inflight for w in pool):
                # Each worker up to its fair share of what is left: 24 tasks at
                # --concurrency 16 on 2 workers are 12 and 12 (not 16 and 8, which left
                # one worker idle while the other ran twice its share).
                left = len(pending) + len(retry) + sum(len(w.inflight) for w in pool)
                share = -(-left // max(1, sum(w.proc.is_alive() for w in pool)))
                for k, w in enumerate(pool):
                    self._fill(w, k, tasks, pending, retry, min(self.concurrency, share))
                wait([w.rows for w in pool] + [w.proc.sentinel for w in pool], timeout=1.0)
                for k, w in enumerate(pool):
                    for _, row in self._drain(w):
                        idle_deaths = 0
                        yield row
                    if w.proc.is_alive():
                        continue
                    self.restarts += 1
                    lost, why = sorted(w.inflight.items()), _death(w.proc.exitcode)
                    idle_deaths = idle_deaths + 1 if not lost else 0
                    if idle_deaths >= MAX_IDLE_DEATHS:
                        raise RuntimeError(f"worker processes die before running anything ({why})")
                    for i, _ in lost:
                        losses[i] += 1
                        if losses[i] > self.retries:
                            yield ResultRow.failed(tasks[i], f"worker process died while running this sample "
                                                             f"({why}; tried {losses[i]} times)").to_dict()
                        else:
                            retry.append(i)
                    _close(w)
                    end_group(w.proc.pid)  # with what its methods started
                    pool[k] = self._spawn(ctx) if pending or retry else None  # type: ignore[call-overload]
                pool = [w for w in pool if w is not None]
        finally:
            _shutdown(pool)

    def _fill(self, w: _Worker, k: int, tasks: Sequence[Task], pending: _Lanes, retry: deque[int],
              cap: int) -> None:
        while len(w.inflight) < cap and w.proc.is_alive() and not w.retrying:
            if retry:  # a retry runs alone: wait until the worker is empty
                if w.inflight:
                    return
                i, is_retry = retry.popleft(), True
            else:
                nxt = pending.take(k)
                if nxt is None:
                    return
                i, is_retry = nxt, False
            try:
                w.tasks.send((i, tasks[i]))
            except (BrokenPipeError, OSError):  # died meanwhile: the sample counts as lost with it
                pass
            w.inflight[i] = is_retry

    @staticmethod
    def _drain(w: _Worker) -> Iterator[tuple[int, dict[str, Any]]]:
        """Rows the worker has sent (also after its death: what it sent before is kept)."""
        while True:
            try:
                if not w.rows.poll():
                    return
                i, row = w.rows.recv()
            except (EOFError, OSError):
                return
            except Exception:  # a message cut off by the worker's death
                return
            if w.inflight.pop(i, None) is not None:
                yield i, row


def _death(exitcode: int | None) -> str:
    if exitcode is not None and exitcode < 0:
        try:
            return f"killed by {signal.Signals(-exitcode).name}"
        except ValueError:
            return f"killed by signal {-exitcode}"
    return f"exit code {exitcode}"


def _close(w: _Worker) -> None:
    for c in (w.tasks, w.rows):
        try:
            c.close()
        except OSError:
            pass


def _shutdown(pool: list[_Worker]) -> None:
    for w in pool:
        try:
            w.tasks.send(None)
        except (BrokenPipeError, OSError):
            pass
    for w in pool:
        if not w.inflight:  # idle: let it exit by itself
            w.proc.join(timeout=2)
        if w.proc.is_alive():
            w.proc.terminate()
    for w in pool:
        w.proc.join(timeout=5)
        if w.proc.is_alive():
            w.proc.kill()
            w.proc.join(timeout=5)
        end_group(w.proc.pid)  # what its methods started and left running (holding our pipes)
        _close(w)


def ray_env_vars(cpus: float = 1) -> dict[str, str]:
    """A Ray actor's thread settings, as a local worker gets them: one BLAS/OpenMP thread and the
    software rasteriser on the actor's own cores (``cpus``); the driver's own values win."""
    return {"OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1"),
            "LP_NUM_THREADS": os.environ.get("LP_NUM_THREADS", str(max(1, int(cpus))))}


def method_file(method: str) -> tuple[Path, str] | None:
    """(the file, the class) of a ``path/to/file.py:Class`` method spec; None for other specs."""
    if not is_file_spec(method):
        return None
    module, cls = split_spec(method)
    return Path(module), cls


def method_sources(tasks: Sequence[Task]) -> tuple[dict[str, str], dict[str, bytes]]:
    """What a Ray actor needs to import each task's ``file.py:Class`` method on a node without the
    driver's folder: ({method spec: file name}, {file name: bytes}) of the file and the ``.py``
    files beside it (its own helper modules)."""
    names: dict[str, str] = {}
    files: dict[str, bytes] = {}
    for method in sorted({t.method for t in tasks}):
        found = method_file(method)
        if found is None or not found[0].is_file():
            continue
        for src in sorted(found[0].resolve().parent.glob("*.py")):
            files.setdefault(src.name, src.read_bytes())
        names[method] = found[0].name
    return names, files


class _RayWorker:
    """The body of a Ray actor: an ``EpisodeRunner`` answering one task per call.

    ``shipped`` maps a ``file.py:Class`` method spec to its file's name in ``files`` (the
    method file and its neighbours, sent by the executor): a node that does not have the
    driver's path writes them to a folder of its own and runs that copy; rows keep the spec
    the run was started with.
    """

    def __init__(self, concurrency: int, grace: float, shipped: dict[str, str] | None = None,
                 files: dict[str, bytes] | None = None) -> None:
        self.runner = EpisodeRunner(concurrency, grace=grace)
        self.shipped = dict(shipped or {})
        self._files = dict(files or {})
        self._here: Path | None = None
        self._lock = threading.Lock()
        self._rows: dict[int, dict[str, Any]] = {}
        self._events: dict[int, threading.Event] = {}
        self._methods: dict[int, str] = {}

    def _local(self, task: Task) -> Task:
        name = self.shipped.get(task.method)
        found = method_file(task.method)
        if name is None or found is None or found[0].is_file():
            return task
        with self._lock:
            if self._here is None:  # this node lacks the driver's folder: write the shipped copy
                self._here = Path(tempfile.mkdtemp(prefix="cgb-method-"))
                for fname, data in self._files.items():
                    (self._here / fname).write_bytes(data)
                sys.path.append(str(self._here))  # so the file's own `import helper` finds its neighbour
        return dataclasses.replace(task, method=f"{self._here / name}:{found[1]}")

    def run(self, key: int, task: Task) -> dict[str, Any]:
        ev = threading.Event()
        with self._lock:
            self._events[key] = ev
            self._methods[key] = task.method
        self.runner.submit(key, self._local(task))
        while not ev.is_set():
            with self._lock:  # one caller at a time collects; rows go to their callers
                for k, row in self.runner.collect(timeout=0.2):
                    row["method"] = self._methods.pop(k, row.get("method"))
                    self._rows[k] = row
                    self._events.pop(k).set()
        with self._lock:
            return self._rows.pop(key)


class RayExecutor:
    """Ray actors on a local or remote cluster (``address``), ``concurrency`` episodes each.

    Each actor declares one CPU and ``gpus_per_worker`` GPUs (Ray hides the GPUs an actor does
    not declare, so HF models would silently run on CPU), gets the thread settings of a local
    worker (``ray_env_vars``, in its ``runtime_env``) and, for a ``file.py:Class`` method, the file
    and the ``.py`` files beside it, which a node without the driver's folder writes to a folder of
    its own and imports (Ray takes a local ``working_dir`` only in ``ray.init``, and the cluster may
    have been started without one). A run's ``--rpm`` / ``--tpm`` buckets move into a named actor
    every node reaches.
    """

    def __init__(self, workers: int = 2, *, address: str | None = None, concurrency: int = 1,
                 grace: float = GRACE_S, gpus_per_worker: float = 0.0) -> None:
        try:
            import ray
        except ImportError:
            raise ImportError(
                "the Ray executor needs the optional dependency: pip install 'cgb[ray]'"
            ) from None
        if gpus_per_worker < 0:
            raise ValueError(f"--gpus-per-worker must be >= 0, got {gpus_per_worker:g}")
        self._ray = ray
        self.workers = workers
        self.concurrency = concurrency
        self.grace = grace
        self.gpus_per_worker = float(gpus_per_worker)
        if not ray.is_initialized():
            if address:
                ray.init(address=address, log_to_driver=False)
            else:
                # A local cluster: give workers this interpreter's import path.
                env = {"env_vars": {"PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}}
                ray.init(num_cpus=max(1, workers), runtime_env=env, log_to_driver=False,
                         include_dashboard=False)
        self._actor = ray.remote(num_cpus=1, num_gpus=self.gpus_per_worker, max_concurrency=concurrency,
                                 max_restarts=1)(_RayWorker)

    def _actor_count(self) -> int:
        """Actors to start: ``workers``, fewer when the cluster lacks the GPUs (no actor waits forever)."""
        n = max(1, self.workers)
        if self.gpus_per_worker > 0:
            gpus = 0.0
            for _ in range(20):  # a cluster started a moment ago may not list its node's GPUs yet
                gpus = float(self._ray.cluster_resources().get("GPU", 0))
                if gpus >= self.gpus_per_worker * n:
                    break
                time.sleep(0.25)
            fit = int(gpus // self.gpus_per_worker)
            if fit < 1:
                raise ValueError(f"--gpus-per-worker {self.gpus_per_worker:g}: the Ray cluster has {gpus:g} GPUs")
            n = min(n, fit)
        return n

    def _start(self, tasks: Sequence[Task]) -> tuple[list[Any], list[Task], Any]:
        """(actors, tasks as the actors get them, the rate-limit actor or None)."""
        ray = self._ray
        shipped, files = method_sources(tasks)
        bucket = None
        rate = next((t.rate for t in tasks if getattr(t, "rate", None) is not None), None)
        if rate is not None and rate.active and not rate.actor:
            name = f"cgb-rate-{uuid.uuid4().hex[:12]}"
            bucket = ray.remote(num_cpus=0)(BucketActor).options(name=name).remote(rate)
            moved = dataclasses.replace(rate, path=None, actor=name)
            tasks = [dataclasses.replace(t, rate=moved) for t in tasks]
        env = {"env_vars": ray_env_vars(1)}
        actors = [self._actor.options(runtime_env=env).remote(self.concurrency, self.grace, shipped, files)
                  for _ in range(self._actor_count())]
        return actors, list(tasks), bucket

    def run(self, tasks: Sequence[Task]) -> Iterator[dict[str, Any]]:
        ray = self._ray
        actors: list[Any] = []
        bucket = None
        try:
            actors, tasks, bucket = self._start(tasks)
            pending = _Lanes(len(tasks), len(actors))
            retried: set[int] = set()
            refs: dict[Any, tuple[int, int]] = {}  # ref -> (task index, actor)
            load = [0] * len(actors)
            while pending or refs:
                while pending and min(load) < self.concurrency:
                    a = load.index(min(load))
                    i = pending.take(a)
                    assert i is not None
                    refs[actors[a].run.remote(i, tasks[i])] = (i, a)
                    load[a] += 1
                ready, _ = ray.wait(list(refs), num_returns=1)
                for r in ready:
                    i, a = refs.pop(r)
                    load[a] -= 1
                    try:
                        yield ray.get(r)
                    except Exception as e:  # a lost actor or node: retried once (Ray restarts the actor)
                        if i not in retried:
                            retried.add(i)
                            pending.put_back(a, i)
                        else:
                            yield ResultRow.failed(tasks[i], f"{type(e).__name__}: {e}").to_dict()
        finally:
            for a in actors + ([bucket] if bucket is not None else []):  # ends their processes
                ray.kill(a, no_restart=True)


def make_executor(kind: str, workers: int, *, address: str | None = None, concurrency: int = 1,
                  gpus_per_worker: float = 0.0) -> Executor:
    """``local`` (processes; ``workers`` 0 = inline) or ``ray``; ``concurrency`` episodes per process;
    ``gpus_per_worker`` GPUs per Ray actor (local workers see every GPU)."""
    if kind == "local":
        if gpus_per_worker:
            raise ValueError("--gpus-per-worker: only with --executor ray (local workers see every GPU)")
        if workers <= 0:
            return InlineExecutor(concurrency)
        return LocalExecutor(workers, concurrency=concurrency)
    if kind == "ray":
        return RayExecutor(max(1, workers), address=address, concurrency=concurrency,
                           gpus_per_worker=gpus_per_worker)
    raise ValueError(f"unknown executor {kind!r}; use 'local' or 'ray'")
