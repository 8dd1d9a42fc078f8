"""``cgb run --subset N``: a random subset, stable for a benchmark and seed, recorded and named."""

from __future__ import annotations

import json
from types import SimpleNamespace

import pytest
from typer.testing import CliRunner

from cgb.benchmark.record import Sample
from cgb.cli import app
from cgb.geometry import Box3D
from cgb.run.provenance import report_provenance
from cgb.run.runner import draw_subset, select, subset_digest


def _samples(n: int) -> list[Sample]:
    return [Sample(sample_id=f"s{i:03d}", scene_id="a", current_scan="a", previous_scan="b", utterance="u",
                   target_id=1, target_label="chair", anchor_ids=[2], anchor_labels=["table"], relation="closest",
                   gt_box=Box3D([0, 0, 0], [1, 1, 1])) for i in range(n)]


def test_the_draw_is_stable_random_and_in_file_order():
    pool = _samples(250)
    a, b = draw_subset(pool, 50, 3), draw_subset(list(reversed(pool)), 50, 3)
    assert [s.sample_id for s in a] == sorted(s.sample_id for s in b)  # the order of the file does not matter
    assert [s.sample_id for s in a] == sorted(s.sample_id for s in a) and len(a) == 50
    other = draw_subset(pool, 50, 4)
    assert {s.sample_id for s in other} != {s.sample_id for s in a}
    assert [s.sample_id for s in a][:50] != [s.sample_id for s in pool][:50]  # not the first 50
    assert subset_digest(a) == subset_digest(list(reversed(a))) != subset_digest(other)
    assert len(select(pool, None, 10, subset=50, subset_seed=3)) == 10
    with pytest.raises(ValueError, match="holds 250"):
        draw_subset(pool, 300, 0)


def test_cgb_run_subset_records_the_draw(tmp_path):
    from tests.run.benchfix import make_bench

    bench = make_bench(tmp_path / "bench", repeat=4)  # 24 samples
    out = tmp_path / "run"
    r = CliRunner().invoke(app, ["run", str(bench), "--method", "lookaround", "--out", str(out), "-j", "0",
                                 "--subset", "5", "--subset-seed", "7", "--quiet",
                                 "--perception-factory", "tests.run.benchfix:oracle_perception"])
    assert r.exit_code == 0, r.output
    cfg = json.loads((out / "config.json").read_text())
    import sqlite3

    ids = sorted(x for (x,) in sqlite3.connect(out / "results.sqlite").execute("SELECT sample_id FROM results"))
    assert len(ids) == 5
    assert cfg["subset"]["n"] == 5 and cfg["subset"]["seed"] == 7
    assert cfg["subset"]["ids"] == subset_digest([SimpleNamespace(sample_id=i) for i in ids])
    line = report_provenance([SimpleNamespace(path=out, config=cfg, rows=[])])[0]
    assert f"subset 5 (seed 7, ids {cfg['subset']['ids']})" in line
    bad = CliRunner().invoke(app, ["run", str(bench), "--method", "lookaround", "--out", str(tmp_path / "r2"),
                                   "-j", "0", "--subset", "99", "--quiet",
                                   "--perception-factory", "tests.run.benchfix:oracle_perception"])
    assert bad.exit_code == 2 and "holds 24" in bad.output and "\n" not in bad.output.strip()


def test_evaluate_takes_a_subset(tmp_path):
    import cgb
    from tests.run.benchfix import make_bench

    bench = make_bench(tmp_path / "bench", repeat=4)
    res = cgb.evaluate("lookaround", bench, subset=3, subset_seed=1, out=tmp_path / "run",
                       perception="oracle/none")
    ids = sorted(r["sample_id"] for r in res)
    assert len(ids) == 3
    assert ids == sorted(s.sample_id for s in draw_subset(cgb.load_benchmark(bench).samples, 3, 1))
