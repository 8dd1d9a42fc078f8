"""End to end on a built synthetic benchmark: cgb build -> cgb run (2 workers, resume) -> cgb report."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from cgb.cli import app
from cgb.run.store import ResultStore


@pytest.mark.slow
def test_build_run_resume_report(tmp_path):
    pytest.importorskip("cgb.memory.writer")
    from cgb.benchmark.build import build_benchmark
    from cgb.geometry import Intrinsics
    from cgb.scenes.synthetic.generator import generate_root

    generate_root(tmp_path / "root", 2, 0)
    bench = tmp_path / "bench"
    build_benchmark(tmp_path / "root", bench, n_samples=8, progress=False,
                    intrinsics=Intrinsics.scannet().scaled(96, 72))
    out = tmp_path / "run"
    base = ["run", str(bench), "-m", "lookaround", "-o", str(out), "-j", "2", "--json", "--quiet"]
    r = CliRunner().invoke(app, [*base, "--limit", "4"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["done"] == 4
    r = CliRunner().invoke(app, base)  # resume: the rest only
    d = json.loads(r.output)
    assert d["skipped"] == 4 and d["done"] == d["selected"] - 4 and d["failed"] == 0
    rows = ResultStore(out / "results.sqlite").rows()
    assert len({row["sample_id"] for row in rows}) == len(rows) == d["selected"]
    assert all(row["actions"] == 18 for row in rows)

    # A method that walks S_c's own pre-rendered sequence is served those frames.
    wg_out = tmp_path / "wg"
    r = CliRunner().invoke(app, ["run", str(bench), "-m", "tests.run.benchfix:SequenceWalker",
                                 "-o", str(wg_out), "-j", "0", "--json", "--quiet", "--limit", "2"])
    assert r.exit_code == 0, r.output
    rows = ResultStore(wg_out / "results.sqlite").rows()
    assert all(row["status"] == "ok" for row in rows), rows[0].get("error")
    # Sealed for the method: the served frames carry no instance layer.
    assert all(row["trace"]["events"][0] == {"module": "walk", "n": 3, "truth": False} for row in rows)
    assert all(row["actions"] == 3 for row in rows)

    # Observing a sequence pose exactly serves the stored frame: no renderer needed.
    from cgb.env import GroundingEnv
    from cgb.memory.reader import MemoryStore

    seq = MemoryStore(bench / "memory" / rows[0]["current_scan"])

    def no_renderer():
        raise AssertionError("rendered a pre-rendered pose")

    env = GroundingEnv("q", memory=seq, renderer=no_renderer, sequence=seq)
    f = env.observe(env.sequence_poses[1])
    assert np.array_equal(f.rgb, seq[1].rgb) and np.array_equal(f.depth, seq[1].depth)

    r = CliRunner().invoke(app, ["report", str(out), "--maps", "1"])
    assert r.exit_code == 0, r.output
    assert (out / "report" / "table1.csv").is_file() and list((out / "report" / "maps").glob("*.png"))
