"""Opening one episode: ``open_episode(bench, sample, perception, size, seed)``, for ``cgb run`` and the API alike.

The runner's task (``cgb.run.tasks``) and ``Benchmark.make_env`` (``cgb.api``)
both call it, so an episode is set up one way: the sample's scene and its
scans come from the per-process cache; the perception is built with the label
map of S_c and S_p by the benchmark's own category table (``cgb build
--categories`` copies it into the benchmark) and the per-sample seed
(``sample_seed``); its VLM is wrapped in a ``MeteredVLM`` that times every call
and sums its usage; observations are rendered at ``size`` (else at the
resolution of the benchmark's frames) by a renderer the caller leases. What
the evaluator keeps of the episode (the sample, the unsealed perception, the
meter, the memory store) is the ``Evaluation``; the method gets only the
``GroundingEnv``.
"""

from __future__ import annotations

import functools
import hashlib
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cgb.benchmark.build import CATEGORIES_FILE
from cgb.benchmark.record import Sample
from cgb.env.environment import GroundingEnv
from cgb.env.sealed import seal_perception
from cgb.geometry import Intrinsics
from cgb.loading import load_object
from cgb.memory.reader import MemoryStore
from cgb.perception.base import Perception
from cgb.perception.questions import NO_USAGE, A, Question, Usage
from cgb.run.worker_cache import WorkerCache
from cgb.scenes.categories import CategoryTable
from cgb.scenes.model import SceneHistory

DEFAULT_PERCEPTION_FACTORY = "cgb.perception.factory:build_perception"
"""``module:function`` with signature ``(cfg, *, labels, seed) -> Perception``."""


def sample_seed(seed: int, sample_id: str) -> int:
    """A stable per-sample seed (independent of Python's hash randomisation)."""
    h = hashlib.sha256(f"{seed}:{sample_id}".encode()).digest()
    return int.from_bytes(h[:4], "little")


def scene_labels(history: SceneHistory, *scan_ids: str, table: CategoryTable | None = None) -> dict[str, dict[int, str]]:
    """Category of every object of the scans, by ``table`` when the benchmark has its own."""
    def cat(o: Any) -> str:
        return table.category_of(o.label) if table is not None else o.category

    return {sid: {oid: cat(o) for oid, o in history.scan(sid).objects.items()} for sid in scan_ids}


@functools.lru_cache(maxsize=8)
def bench_table(bench: str) -> CategoryTable | None:
    """``BENCH/categories.tsv`` (written by ``cgb build --categories``) as a table, else None."""
    path = Path(bench) / CATEGORIES_FILE
    return CategoryTable.read(path) if path.is_file() else None


class MeteredVLM:
    """Forwards to a VLM, timing every ``ask`` and summing the usage of its answers (thread-safe)."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.name = inner.name
        self.seconds = 0.0
        self.used = NO_USAGE
        """The answers' usage (a call whose answer carries none counts as one call)."""
        self._lock = threading.Lock()

    def ask(self, question: Question[A]) -> A:
        t0 = time.perf_counter()
        try:
            answer = self.inner.ask(question)
        finally:
            with self._lock:
                self.seconds += time.perf_counter() - t0
        with self._lock:
            self.used = self.used + Usage.of(answer)
        return answer

    def unanswered(self) -> Usage:
        """What the backend was billed for replies that gave no answer (no calls counted)."""
        u = getattr(self.inner, "unanswered", None)
        if not isinstance(u, Usage):
            return NO_USAGE
        return Usage(prompt_tokens=int(u.prompt_tokens), completion_tokens=int(u.completion_tokens),
                     cost_usd=float(u.cost_usd), calls=0)

    def usage(self) -> Usage:
        """Every call made so far, answered or billed."""
        with self._lock:
            used = self.used
        return used + self.unanswered()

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


@dataclass
class Evaluation:
    """What the evaluator keeps of one open episode, out of the method's reach."""

    sample: Sample
    """The benchmark sample: target, anchors, ground-truth box."""
    perception: Perception
    """The perception as built (not sealed), its VLM behind ``meter``."""
    meter: MeteredVLM
    memory: Callable[[], MemoryStore]
    """S_p's memory store, opened on first use."""
    intrinsics: Intrinsics
    """The camera of the episode's observations."""
    timings: dict[str, float] = field(default_factory=dict)
    """``load_s`` (scene and memory), ``setup_s`` (perception), seconds."""


def open_episode(bench: str | Path, sample: Sample, perception: Any = None, *, size: tuple[int, int] | None = None,
                 seed: int = 0, budget: int | None = None, cache: WorkerCache,
                 renderer: Callable[[Any, Intrinsics], Any] | None = None,
                 factory: str = DEFAULT_PERCEPTION_FACTORY, by_hand: bool = False) -> tuple[GroundingEnv, Evaluation]:
    """The environment of one sample and what the evaluator keeps of it.

    ``perception``: the config the ``factory`` (``module:function``) builds from (None: its default).
    ``size``: (width, height) of observations, None = the benchmark frames' own. ``renderer``:
    ``(scan, intrinsics) -> Renderer`` (the runner's lease, keeping it alive through the
    episode; default ``cache.renderer``). ``by_hand``: offer the sealed perception as
    ``env.perception`` (the API's episodes; a method in ``cgb run`` gets its own at construction).
    """
    bench = str(bench)
    t0 = time.perf_counter()
    history = cache.scene(cache.scene_root(bench), sample.scene_id)
    current = history.scan(sample.current_scan)
    labels = scene_labels(history, sample.current_scan, sample.previous_scan, table=bench_table(bench))
    sequence = cache.store(bench, sample.current_scan, required=False)

    def memory() -> MemoryStore:  # opened when the method first reads memory
        return cache.store(bench, sample.previous_scan)

    if size is not None:
        intr = Intrinsics.scannet().scaled(*size)
    else:
        intr = (sequence if sequence is not None else memory()).intrinsics
    timings = {"load_s": time.perf_counter() - t0}
    t1 = time.perf_counter()
    built = load_object(factory)(perception, labels=labels, seed=sample_seed(seed, sample.sample_id))
    meter = MeteredVLM(built.vlm)
    built.vlm = meter
    timings["setup_s"] = time.perf_counter() - t1
    draw = renderer or cache.renderer
    env = GroundingEnv(sample, memory=memory, renderer=lambda: draw(current, intr), sequence=sequence,
                       budget=budget, intrinsics=intr, perception=seal_perception(built) if by_hand else None)
    return env, Evaluation(sample, built, meter, memory, intr, timings)
