"""``EpisodeRunner``: several episodes at once on threads of one process, each within its budget.

An episode spends most of its wall time waiting on the VLM, so one process
keeps up to ``concurrency`` of them in flight (``--concurrency``); rendering
stays serialised by the renderer's process-wide GL lock, and the per-process
``WorkerCache`` is thread-safe. Every executor uses this class: inline
(``--workers 0``), in each worker process, and in each Ray actor.

An episode that overruns its ``sample_timeout`` stops itself at its next
deadline check (every VLM request, observation and memory read checks it);
one stuck elsewhere is given up ``grace`` seconds later: its failed row (with
the VLM usage recorded so far) is returned at once and its thread, no longer
counted, is left to finish on its own and its late row dropped.
"""

from __future__ import annotations

import itertools
import queue
import threading
import time
import traceback
from typing import Any

from cgb.run import tasks as _tasks
from cgb.run.rows import ResultRow, failure_text
from cgb.run.tasks import Task, run_one
from cgb.run.worker_cache import WorkerCache

GRACE_S = 10.0
"""Seconds past a sample's budget before its episode is given up."""


class EpisodeRunner:
    """Runs tasks on threads of this process; ``collect`` returns rows as episodes finish.

    Callers keep at most ``concurrency`` episodes in flight (``free`` says how many more
    fit). ``KeyboardInterrupt`` / ``SystemExit`` raised inside an episode fail its sample
    (a Ctrl-C of the user arrives in the main thread, never in an episode's thread).
    """

    def __init__(self, concurrency: int = 1, *, cache: WorkerCache | None = None, grace: float = GRACE_S) -> None:
        if concurrency < 1:
            raise ValueError(f"EpisodeRunner: concurrency must be >= 1, got {concurrency}")
        self.concurrency = concurrency
        self.cache = cache
        (cache or _tasks._CACHE).fit(concurrency)
        self.grace = grace
        self._done: queue.Queue = queue.Queue()
        self._running: dict[int, tuple[Any, Task, float, dict[str, Any]]] = {}
        self._lock = threading.Lock()
        self._tokens = itertools.count()

    @property
    def inflight(self) -> int:
        with self._lock:
            return len(self._running)

    @property
    def free(self) -> int:
        return max(0, self.concurrency - self.inflight)

    def submit(self, key: Any, task: Task) -> None:
        """Start ``task``; its row comes back from ``collect`` paired with ``key``."""
        token = next(self._tokens)
        live: dict[str, Any] = {}
        with self._lock:
            self._running[token] = (key, task, time.monotonic(), live)
        threading.Thread(target=self._work, args=(token, task, live), daemon=True,
                         name=f"episode-{token}").start()

    def _work(self, token: int, task: Task, live: dict[str, Any]) -> None:
        try:
            row: Any = run_one(task, self.cache, live)
        except BaseException as e:  # run_one returns failed rows; this is a bug, MemoryError, or an
            # exit / interrupt raised where run_one does not catch it (its limits, its renderer lease)
            row = ResultRow.failed(task, failure_text(e), traceback.format_exc()).to_dict()
        self._done.put((token, row))

    def collect(self, timeout: float | None = None) -> list[tuple[Any, dict[str, Any]]]:
        """Rows of episodes that finished (waiting up to ``timeout`` s for the first one)."""
        if self.inflight == 0 and self._done.empty():
            return []
        wait = self._next_give_up()
        if timeout is not None:
            wait = timeout if wait is None else min(wait, timeout)
        got = []
        try:
            got.append(self._done.get(timeout=wait) if wait is None or wait > 0 else self._done.get_nowait())
            while True:
                got.append(self._done.get_nowait())
        except queue.Empty:
            pass
        out: list[tuple[Any, dict[str, Any]]] = []
        for token, row in got:
            with self._lock:
                entry = self._running.pop(token, None)
            if entry is None:
                continue  # given up earlier; its late row is dropped
            out.append((entry[0], row))
        out.extend(self._give_up_overdue())
        return out

    def _overdue_at(self, task: Task, started: float) -> float | None:
        return None if task.sample_timeout is None else started + task.sample_timeout + self.grace

    def _next_give_up(self) -> float | None:
        with self._lock:
            times = [self._overdue_at(t, s) for _, t, s, _ in self._running.values()]
        times = [t for t in times if t is not None]
        return None if not times else max(0.0, min(times) - time.monotonic())

    def _give_up_overdue(self) -> list[tuple[Any, dict[str, Any]]]:
        now = time.monotonic()
        out = []
        with self._lock:
            overdue = [(tok, e) for tok, e in self._running.items()
                       if (at := self._overdue_at(e[1], e[2])) is not None and now >= at]
            for tok, _ in overdue:
                del self._running[tok]
        for _, (key, task, _started, live) in overdue:
            meter = live.get("vlm")
            row = ResultRow.failed(task, f"SampleTimeout: sample exceeded its time budget of {task.sample_timeout:g} s "
                                         f"(given up {self.grace:g} s later, still running)",
                                   usage=None if meter is None else meter.usage())
            out.append((key, row.to_dict()))
        return out
