"""One episode, set up and measured in one place: a sample gives the same row through ``cgb run``,
``cgb.evaluate`` and ``Benchmark.make_env`` + ``Benchmark.score``, on a benchmark built with its own
category table (``cgb build --categories``)."""

from __future__ import annotations

from importlib import resources

import pytest
from typer.testing import CliRunner

import cgb
from cgb.benchmark.build import build_benchmark
from cgb.cli import app
from cgb.geometry import Intrinsics
from cgb.methods.factory import make_method
from cgb.report.export import flat_rows
from cgb.report.tables import load_run
from cgb.scenes.synthetic.generator import generate_root

RENAMED = {"chair": "perch", "table": "worktop"}
"""The benchmark's own table: the default one with these two categories renamed."""

SHARED = ("perception", "iou", "acc25", "acc50", "actions", "trans_s", "rot_s", "total_s", "trans3d_s",
          "vlm_calls", "prompt_tokens", "completion_tokens", "cost_usd",
          *(f"pred_{k}" for k in ("cx", "cy", "cz", "sx", "sy", "sz")))


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("one-episode")
    generate_root(tmp / "root", 1, seed=0)
    lines = (resources.files("cgb") / "data" / "3rscan-categories.tsv").read_text(encoding="utf-8").splitlines()
    table = [lines[0]]
    for line in lines[1:]:
        cells = line.split("\t")
        cells[-1] = RENAMED.get(cells[-1], cells[-1])
        table.append("\t".join(cells))
    (tmp / "mine.tsv").write_text("\n".join(table) + "\n", encoding="utf-8")
    build_benchmark(tmp / "root", tmp / "bench", n_samples=6, seed=0, intrinsics=Intrinsics.scannet().scaled(96, 72),
                    progress=False, categories=tmp / "mine.tsv", workers=0)
    return tmp / "bench"


def _flat(score: dict) -> dict:
    """``Benchmark.score``'s measures in the columns of ``cgb export``."""
    box = score["pred_box"] or [None] * 6
    out = {**score, **{f"pred_{k}": v for k, v in zip(("cx", "cy", "cz", "sx", "sy", "sz"), box, strict=True)}}
    out.update({f"module_{m}": v for m, v in (score["modules"] or {}).items()})
    return out


@pytest.mark.parametrize("method", ["mcg", "cag"])
def test_one_sample_gives_one_row_three_ways(bench, tmp_path, method):
    b = cgb.load_benchmark(bench)
    sample = next(s for s in b.samples if s.target_label == "worktop")  # a category of this table only
    r = CliRunner().invoke(app, ["run", str(bench), "-m", method, "--out", str(tmp_path / "run"), "--workers", "0",
                                 "--sample-ids", sample.sample_id, "-q"])
    assert r.exit_code == 0, r.output
    (via_cli,) = flat_rows(load_run(tmp_path / "run"))
    (via_api,) = cgb.evaluate(method, b, samples=[sample.sample_id], out=tmp_path / "evaluate")
    env = b.make_env(sample.sample_id)
    by_hand = _flat(b.score(env, make_method(method, env.perception).run(env)))
    modules = sorted(k for k in via_cli if k.startswith("module_"))
    assert modules and sorted(k for k in by_hand if k.startswith("module_")) == modules
    for field in (*SHARED, *modules):
        assert via_cli[field] == via_api[field] == by_hand[field], field
    assert via_cli["status"] == "ok" and via_cli["perception"] == "oracle/vlm"
    # The oracle knew the objects by the benchmark's own categories: it found a "worktop" to box.
    assert via_cli["module_detection"] is not None and via_cli["actions"] > 0


def test_score_without_a_prediction_counts_the_calls_made_by_hand(bench):
    b = cgb.load_benchmark(bench)
    s = b.samples[0]
    env = b.make_env(s.sample_id, perception="oracle/none")
    from cgb.perception.questions import QueryAnalysis

    env.perception.vlm.ask(QueryAnalysis(query=s.utterance))
    env.submit(s.gt_box)
    score = b.score(env)
    assert score["iou"] == pytest.approx(1.0) and score["acc25"] and score["acc50"]
    assert score["vlm_calls"] == 1 and score["actions"] == 0 and score["trajectory"] and score["trans3d_s"] == 0.0
    assert score["perception"] == "oracle/none" and set(score["modules"]) >= {"query_analysis", "projection"}
