"""Executors: run ``run_one`` over tasks and yield rows as they finish.

``InlineExecutor`` runs in the calling process (``--workers 0``; debugging and
tests). ``LocalExecutor`` uses a ``ProcessPoolExecutor`` with the ``spawn``
context, so every worker makes its own GL context and renderer; workers
ignore SIGINT so that Ctrl-C reaches only the main process, which stops the
pool. A worker that dies (segfault, OOM kill) breaks the pool: the pool is
rebuilt and the tasks that were in flight are rerun one at a time; a task
that kills its worker ``max_attempts`` times running alone is recorded failed
("worker process died"), the others complete.
``RayExecutor`` runs the same function as a Ray remote task (optional extra
``cgb[ray]``); the benchmark root must be on a path every node can read.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import sys
from collections import deque
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Protocol

from cgb.eval.tasks import Task, failure_row, run_one


class Executor(Protocol):
    """Runs tasks; yields one row per task, in completion order."""

    workers: int

    def run(self, tasks: Sequence[Task]) -> Iterator[dict[str, Any]]: ...


class InlineExecutor:
    """Runs tasks one after another in this process."""

    workers = 0

    def run(self, tasks: Sequence[Task]) -> Iterator[dict[str, Any]]:
        for t in tasks:
            yield run_one(t)


def _worker_init(render_threads: int = 0) -> None:
    # Ctrl-C is the main process's business; it stops the pool.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    limit_render_threads(render_threads)


def limit_render_threads(render_threads: int) -> None:
    """Pool initializer: cap Mesa llvmpipe's raster threads in this worker (before its GL context).

    llvmpipe starts one raster thread per core in every process; with N workers on C
    cores that oversubscribes the machine, so each gets C // N. A user's value wins.
    """
    if render_threads > 0:
        os.environ.setdefault("LP_NUM_THREADS", str(render_threads))


def render_threads_per_worker(workers: int) -> int:
    """Cores per worker for the software rasteriser (at least 1)."""
    return max(1, (os.cpu_count() or 1) // max(1, workers))


def _terminate(pool: ProcessPoolExecutor) -> None:
    procs = list(getattr(pool, "_processes", {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(timeout=5)


class LocalExecutor:
    """A process pool on this machine; rebuilt when a worker dies."""

    def __init__(self, workers: int = 2, *, start_method: str = "spawn", max_attempts: int = 2) -> None:
        if workers < 1:
            raise ValueError(f"LocalExecutor: workers must be >= 1, got {workers}")
        self.workers = workers
        self.start_method = start_method
        self.max_attempts = max_attempts
        self.restarts = 0
        """How many times the pool was rebuilt after a worker died."""

    def run(self, tasks: Sequence[Task]) -> Iterator[dict[str, Any]]:
        pending: deque[int] = deque(range(len(tasks)))
        # Tasks in flight when a worker died; each reruns alone, so only the one that kills
        # its worker again is blamed (and recorded failed after ``max_attempts`` solo deaths).
        suspects: deque[int] = deque()
        solo_deaths = [0] * len(tasks)
        window = 2 * self.workers  # bounded in-flight work: quick to stop, little to resubmit
        ctx = mp.get_context(self.start_method)
        while pending or suspects:
            pool = ProcessPoolExecutor(
                self.workers, mp_context=ctx, initializer=_worker_init,
                initargs=(render_threads_per_worker(self.workers),),
            )
            inflight: dict[Future, int] = {}
            broken = False
            try:
                while (pending or suspects or inflight) and not broken:
                    if suspects:
                        if not inflight:
                            i = suspects.popleft()
                            inflight[pool.submit(run_one, tasks[i])] = i
                    else:
                        while pending and len(inflight) < window:
                            i = pending.popleft()
                            inflight[pool.submit(run_one, tasks[i])] = i
                    done, _ = wait(inflight, return_when=FIRST_COMPLETED)
                    for fut in done:
                        i = inflight.pop(fut)
                        try:
                            yield fut.result()
                        except BrokenProcessPool:
                            broken = True
                            inflight[fut] = i  # handled below with the rest
                        except Exception as e:  # e.g. a task that cannot be pickled
                            yield failure_row(tasks[i], f"{type(e).__name__}: {e}")
                if broken:
                    self.restarts += 1
                    lost = sorted(inflight.values())
                    if len(lost) == 1:
                        solo_deaths[lost[0]] += 1
                    for i in lost:
                        if solo_deaths[i] >= self.max_attempts:
                            yield failure_row(tasks[i], "worker process died while running this sample")
                        else:
                            suspects.append(i)
            finally:
                _terminate(pool)


class RayExecutor:
    """Ray remote tasks on a local or remote cluster (``address``)."""

    def __init__(self, workers: int = 2, *, address: str | None = None, max_retries: int = 1) -> None:
        try:
            import ray
        except ImportError:
            raise ImportError(
                "the Ray executor needs the optional dependency: pip install 'cgb[ray]'"
            ) from None
        self._ray = ray
        self.workers = workers
        if not ray.is_initialized():
            if address:
                ray.init(address=address, log_to_driver=False)
            else:
                # A local cluster: give workers this interpreter's import path.
                env = {"env_vars": {"PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}}
                ray.init(num_cpus=max(1, workers), runtime_env=env, log_to_driver=False,
                         include_dashboard=False)
        self._remote = ray.remote(max_retries=max_retries)(run_one)

    def run(self, tasks: Sequence[Task]) -> Iterator[dict[str, Any]]:
        ray = self._ray
        pending = deque(range(len(tasks)))
        refs: dict[Any, int] = {}
        window = 2 * max(1, self.workers)
        try:
            while pending or refs:
                while pending and len(refs) < window:
                    i = pending.popleft()
                    refs[self._remote.remote(tasks[i])] = i
                ready, _ = ray.wait(list(refs), num_returns=1)
                for r in ready:
                    i = refs.pop(r)
                    try:
                        yield ray.get(r)
                    except Exception as e:  # a lost worker or node after Ray's retries
                        yield failure_row(tasks[i], f"{type(e).__name__}: {e}")
        finally:
            for r in refs:
                ray.cancel(r, force=True)


def make_executor(kind: str, workers: int, *, address: str | None = None) -> Executor:
    """``local`` (process pool; ``workers`` 0 = inline) or ``ray``."""
    if kind == "local":
        return InlineExecutor() if workers <= 0 else LocalExecutor(workers)
    if kind == "ray":
        return RayExecutor(max(1, workers), address=address)
    raise ValueError(f"unknown executor {kind!r}; use 'local' or 'ray'")
