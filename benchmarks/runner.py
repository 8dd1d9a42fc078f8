"""Evaluation throughput: samples per minute of the reference method, and the runner's overhead.

Run: .venv/bin/python benchmarks/runner.py [--bench DIR] [--scenes 4] [--samples 28] [--size 320x240]

Without ``--bench`` a synthetic benchmark is made in a temporary folder
(``cgb.scenes.synthetic`` rooms; memory rendered by ``cgb build`` when the
memory module is available, else samples only: observations are rendered at
``--size`` either way). Measures:
- ``lookaround`` (oracle perception) with 1 and 2 worker processes: samples per
  minute over the whole run, pool start-up included;
- the runner's own overhead per sample: the ``noop`` method (no observation,
  so no rendering and no perception calls) run inline, cold (first run in the
  process: scene load included) and warm (scenes cached), everything else
  included: task building, scene/label lookup, perception and method
  construction, env, scoring, the SQLite commit per row.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from cgb.run.executors import InlineExecutor
from cgb.run.runner import RunConfig, run


def make_bench(tmp: Path, n_scenes: int, n_samples: int, size: tuple[int, int]) -> Path:
    from cgb.geometry import Intrinsics
    from cgb.scenes.synthetic.generator import generate_root

    root, bench = tmp / "root", tmp / "bench"
    generate_root(root, n_scenes, 0)
    try:
        import cgb.memory.writer  # noqa: F401
    except ImportError:
        return _samples_only(root, bench, n_samples)
    from cgb.benchmark.build import build_benchmark

    build_benchmark(root, bench, n_samples=n_samples, workers=2, progress=False,
                    intrinsics=Intrinsics.scannet().scaled(*size))
    return bench


def _samples_only(root: Path, bench: Path, n_samples: int) -> Path:
    from cgb.benchmark.build import _describe_all, class_sets
    from cgb.benchmark.samples import make_samples, write_samples
    from cgb.scenes import load_root

    scenes = load_root(root)
    classes = class_sets(scenes, min(4, len(scenes)))
    descs, _, _ = _describe_all(scenes, classes, 6, 0, False)
    bench.mkdir(parents=True, exist_ok=True)
    write_samples(bench / "samples.jsonl", make_samples(scenes, descs, total=n_samples, seed=0))
    (bench / "manifest.json").write_text(json.dumps({"root": str(root), "memory": None}))
    return bench


def timed(cfg: RunConfig, **kw) -> tuple[float, int, dict[str, float]]:
    """Wall seconds, rows stored, and per-phase sums over the rows (``timings``)."""
    from cgb.run.store import ResultStore

    t0 = time.perf_counter()
    o = run(cfg, progress=False, **kw)
    sec = time.perf_counter() - t0
    sums: dict[str, float] = {}
    with ResultStore(Path(cfg.out) / "results.sqlite") as s:
        for r in s.rows():
            for k, v in (r["timings"] or {}).items():
                sums[k] = sums.get(k, 0.0) + v
    return sec, o.done, sums


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bench", type=Path)
    ap.add_argument("--scenes", type=int, default=4)
    ap.add_argument("--samples", type=int, default=28)
    ap.add_argument("--size", default="320x240")
    a = ap.parse_args()
    w, h = (int(v) for v in a.size.lower().split("x"))
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        t0 = time.perf_counter()
        bench = a.bench or make_bench(tmp, a.scenes, a.samples, (w, h))
        n = sum(1 for line in (bench / "samples.jsonl").read_text().splitlines() if line.strip())
        print(f"benchmark {bench}: {n} samples ({time.perf_counter() - t0:.1f} s to make), "
              f"observations {w}x{h}")
        for workers in (1, 2):
            cfg = RunConfig(bench=bench, out=tmp / f"look{workers}", method="lookaround",
                            workers=workers, render_size=(w, h))
            sec, done, sums = timed(cfg)
            print(f"lookaround, {workers} worker(s): {done} samples in {sec:.1f} s = "
                  f"{60 * done / sec:.1f} samples/min (pool start-up included; "
                  f"{1000 * sums['total_s'] / done:.0f} ms per sample inside the workers)")
        for label in ("cold", "warm"):
            cfg = RunConfig(bench=bench, out=tmp / f"noop-{label}", method="noop", workers=0,
                            render_size=(w, h))
            sec, done, sums = timed(cfg, executor=InlineExecutor())
            load = sums.get("load_s", 0.0)
            print(f"runner overhead ({label}): {1000 * (sec - load) / done:.1f} ms per sample "
                  f"without scene reading, {1000 * sec / done:.1f} ms with it "
                  f"({load:.2f} s reading scenes over {done} samples)")

if __name__ == "__main__":
    main()
