"""The Python API: benchmarks, episodes and evaluation from a notebook or a script.

    import cgb
    bench = cgb.load_benchmark("out/demo/bench")
    bench.samples[0].utterance                      # the benchmark's samples (cgb.benchmark.record.Sample)
    env = bench.make_env(bench.samples[0].sample_id, perception="oracle/vlm")
    frame = env.observe(env.start_pose)             # one paid look: a Frame without the instance layer
    dets = env.perception.detector.detect(frame, ["chair"])
    env.submit(None)
    bench.score(env)                                # {'iou': ..., 'acc25': ..., 'actions': ..., ...}
    bench.score(env, MyMethod(env.perception).run(env))   # a method's answer, scored as `cgb run` scores it
    results = cgb.evaluate(MyMethod, bench, limit=20)
    results.summary()                               # Acc@0.25 / Acc@0.5 / costs, as in `cgb report`
    results.to_pandas()                             # one row per sample (needs pandas)

``evaluate`` runs through the same runner as ``cgb run`` (same scoring,
same SQLite results, resumable when given ``out=``); its results table is
the rows of ``cgb export``. ``make_env`` opens an episode with the runner's own
function (``cgb.run.episode.open_episode``: the benchmark's category table,
the per-sample seed, the observation size) and ``score`` measures it with the
runner's measures (``cgb.run.measures``), so a sample gives the same numbers
either way. Episodes made by ``make_env`` are sealed exactly as in ``cgb
run``: frames without ``truth``, a perception behind stand-ins. A perception
is spelled as everywhere else (``cgb.perception.config``).
"""

from __future__ import annotations

import tempfile
import warnings
import weakref
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cgb.benchmark.manifest import read_manifest
from cgb.benchmark.record import Sample
from cgb.env import GroundingEnv
from cgb.methods.base import Prediction, Trace
from cgb.perception.config import PerceptionConfig, perception_config
from cgb.report.export import flat_rows
from cgb.report.tables import load_run, report_json, summaries
from cgb.run.episode import Evaluation, open_episode
from cgb.run.measures import hits, measure_answer, measure_costs, usage_measures
from cgb.run.preflight import check_run
from cgb.run.runner import RunConfig, read_samples, run, select
from cgb.run.worker_cache import WorkerCache

_EVALUATIONS: weakref.WeakKeyDictionary[GroundingEnv, Evaluation] = weakref.WeakKeyDictionary()


def _perception_config(perception: Any) -> PerceptionConfig:
    """A spelling (``"oracle/paper"``, ``"openai:MODEL"``, what results name: ``cgb.perception.config``),
    a dict of ``PerceptionConfig`` fields, a ``PerceptionConfig``, or None (the default, ``oracle/vlm``)."""
    if perception is None or isinstance(perception, PerceptionConfig):
        return (perception or PerceptionConfig()).validate()
    if isinstance(perception, dict):
        return PerceptionConfig.from_dict(perception).validate()
    if isinstance(perception, str):
        cfg = perception_config(perception)
        if "/" not in perception and "=" not in perception:  # the API read these without noise before
            old = perception_config(perception, noise="none").name
            warnings.warn(f"perception={perception!r} means {cfg.name!r}, as in `cgb run` and every result "
                          f"(noise preset {cfg.noise!r} wherever an oracle is used); before this release the "
                          f"Python API read it as {old!r}: write that for the noise-free oracle. This note goes "
                          "away in the next release.", FutureWarning, stacklevel=3)
        return cfg
    raise TypeError(f"perception: expected a name, a dict or a PerceptionConfig, got {type(perception).__name__}")


@dataclass
class Benchmark:
    """A built benchmark root (``cgb build``): its manifest and test samples."""

    path: Path
    manifest: dict[str, Any]
    samples: list[Sample]

    def sample(self, sample_id: str) -> Sample:
        for s in self.samples:
            if s.sample_id == sample_id:
                return s
        raise KeyError(f"{self.path}: no sample {sample_id!r}")

    def make_env(self, sample_id: str, perception: Any = None, *, budget: int | None = None,
                 size: tuple[int, int] | None = None, seed: int = 0) -> GroundingEnv:
        """An episode of one sample, opened as ``cgb run`` opens it; ``env.perception`` is its perception."""
        env, ev = open_episode(self.path, self.sample(sample_id), _perception_config(perception), size=size,
                               seed=seed, budget=budget, cache=_cache(), by_hand=True)
        ev.memory()  # a missing memory folder fails here, not at the first look
        _EVALUATIONS[env] = ev
        return env

    def score(self, env: GroundingEnv, prediction: Prediction | None = None) -> dict[str, Any]:
        """The measures of an episode from ``make_env``, as ``cgb run`` records them: the predicted box
        (``prediction``'s, else the one given to ``env.submit``), its IoU with the ground truth and the
        hits, costs and trajectory, module outcomes and VLM usage (a method's trace, else every call
        made through ``env.perception``)."""
        ev = _EVALUATIONS.get(env)
        if ev is None:
            raise ValueError("score: this environment was not made by Benchmark.make_env")
        out = measure_answer(env, ev, prediction if prediction is not None else Prediction(None, Trace()))
        if prediction is None:
            out.update(usage_measures(ev.meter.usage()))
        return {"sample_id": ev.sample.sample_id, "perception": ev.perception.name, **out, **hits(out["iou"]),
                **measure_costs(env)}


_WORKER_CACHE: list[Any] = []


def _cache() -> Any:
    if not _WORKER_CACHE:
        _WORKER_CACHE.append(WorkerCache())
    return _WORKER_CACHE[0]


def load_benchmark(path: str | Path) -> Benchmark:
    """Read a benchmark root: ``manifest.json`` and ``samples.jsonl`` (errors name the file and line)."""
    p = Path(path)
    manifest = read_manifest(p)
    return Benchmark(p.resolve(), manifest, read_samples(p))


class Results(Sequence[dict[str, Any]]):
    """One flat row per sample (the columns of ``cgb export``); ``pandas.DataFrame(results)`` works."""

    def __init__(self, rows: list[dict[str, Any]], run: Path) -> None:
        self.rows = rows
        self.run = run
        """The run folder holding ``results.sqlite`` and ``config.json`` (``cgb report`` reads it)."""

    def __len__(self) -> int:
        return len(self.rows)

    def __getitem__(self, i: Any) -> Any:
        return self.rows[i]

    def __iter__(self) -> Iterator[dict[str, Any]]:
        return iter(self.rows)

    @property
    def columns(self) -> list[str]:
        return list(self.rows[0]) if self.rows else []

    def to_pandas(self) -> Any:
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("Results.to_pandas needs pandas: pip install pandas") from None
        return pd.DataFrame(self.rows)

    def summary(self) -> dict[str, Any]:
        """Acc@0.25 / Acc@0.5 (%) overall, unique, multiple, and costs per sample and in the paper's unit."""
        data = load_run(self.run)
        (doc,) = report_json(summaries([data]), [data])["methods"][:1] or [{}]
        return doc

    def __repr__(self) -> str:
        ok = sum(r["status"] == "ok" for r in self.rows)
        hits = sum(bool(r["acc25"]) for r in self.rows)
        return f"Results({len(self.rows)} samples, {ok} ok, Acc@0.25 {100 * hits / max(1, len(self.rows)):.1f}%)"


def _method_spec(method: Any) -> str:
    if isinstance(method, str):
        return method
    cls = method if isinstance(method, type) else type(method)
    if "<locals>" in cls.__qualname__:
        raise ValueError(f"evaluate: {cls.__qualname__} is defined inside a function; define it at module level")
    return f"{cls.__module__}:{cls.__qualname__}"


def evaluate(method: Any, bench: Benchmark | str | Path, *, perception: Any = None, samples: list[str] | None = None,
             limit: int | None = None, out: str | Path | None = None, workers: int = 0,
             method_options: dict[str, Any] | None = None, seed: int = 0, budget: int | None = None,
             size: tuple[int, int] | None = None, progress: bool = False, allow_mixed: bool = False,
             subset: int | None = None, subset_seed: int | None = None) -> Results:
    """Run ``method`` (a class taking ``(perception, **options)``, or a ``cgb run --method`` name) on
    ``bench`` and return its results table. Checks the setup first (``cgb.run.preflight``); ``out``
    keeps the run folder (resumable; default: a temporary folder; one holding results of another
    benchmark, method source or code version raises ``MixedRun`` unless ``allow_mixed``);
    ``workers=0`` runs in this process, which a class defined in a notebook needs. ``subset``
    draws that many samples at random (stable for the benchmark and ``subset_seed``, default
    ``seed``), as ``cgb run --subset``."""
    b = bench if isinstance(bench, Benchmark) else load_benchmark(bench)
    spec = _method_spec(method)
    if spec.startswith("__main__:") and workers:
        raise ValueError("evaluate: a class defined in __main__ (a notebook) needs workers=0")
    folder = Path(out) if out is not None else Path(tempfile.mkdtemp(prefix="cgb-run-"))
    cfg = RunConfig(bench=b.path, out=folder, method=spec, method_options=dict(method_options or {}),
                    perception=_perception_config(perception), seed=seed, workers=workers, limit=limit,
                    samples=samples, budget=budget, render_size=size, allow_mixed=allow_mixed,
                    subset=subset, subset_seed=subset_seed)
    check_run(cfg, select(b.samples, samples, limit, subset, cfg.subset_seed_used))
    run(cfg, progress=progress)
    data = load_run(folder)
    data.rows = [r for r in data.rows if r["method"] == spec and r["config_hash"] == cfg.hash]
    return Results(flat_rows(data), folder)
