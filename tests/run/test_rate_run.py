"""A run's --rpm / --tpm: one set of buckets in the run folder for every worker process and thread."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from cgb.cli import app
from cgb.run.runner import RATE_FILE, RunConfig, make_tasks, read_samples, run
from cgb.run.store import ResultStore
from tests.perception.fake_openai import FakeOpenAIServer, by_kind
from tests.perception.test_ratelimit import within_bucket
from tests.run.benchfix import SIZE, make_bench

REPLIES = {"query_classification": '{"verifiable": false}', "relation_parsing": '{"reasoning": "near"}'}


@pytest.fixture(autouse=True)
def _key(monkeypatch) -> None:
    monkeypatch.setenv("OPENAI_API_KEY", "sk-test-RATE-RUN-0123456789")


def test_workers_of_a_run_share_its_request_limit(tmp_path):
    bench = make_bench(tmp_path / "bench", repeat=2)  # 12 samples, 24 requests
    with FakeOpenAIServer(by_kind(REPLIES)) as server:
        cfg = RunConfig(bench=bench, out=tmp_path / "run", method="tests.run.benchfix:AskTwice",
                        perception={"base_url": server.base_url, "cache": None}, render_size=SIZE,
                        perception_factory="tests.run.benchfix:openai_perception", workers=2, concurrency=4,
                        rpm=240)  # 4 a second, 4 at once
        o = run(cfg, progress=False)
    assert (o.done, o.failed) == (12, 0)
    times = [r.time for r in server.requests]
    assert len(times) == 24
    assert within_bucket(times, rate=4.0, burst=4.0, slack=8)  # 2 workers x 4 episodes in flight
    assert (tmp_path / "run" / RATE_FILE).is_file()
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert (config["rpm"], config["tpm"]) == (240, None)
    rows = ResultStore(tmp_path / "run" / "results.sqlite").rows()
    assert any(r["timings"].get("vlm_rate_wait_s", 0) > 0 for r in rows)
    # The limit does not change results: same config hash as without it.
    assert cfg.hash == RunConfig(bench=bench, out=tmp_path / "x", method=cfg.method, perception=cfg.perception,
                                 render_size=SIZE, perception_factory=cfg.perception_factory).hash


def test_tasks_carry_the_run_folder_bucket(tmp_path):
    bench = make_bench(tmp_path / "bench")
    cfg = RunConfig(bench=bench, out=tmp_path / "run", method="lookaround", rpm=60, tpm=90000)
    (task, *_) = make_tasks(cfg, read_samples(bench))
    assert (task.rate.rpm, task.rate.tpm) == (60, 90000)
    assert task.rate.path == str((tmp_path / "run" / RATE_FILE).resolve())
    assert make_tasks(RunConfig(bench=bench, out=tmp_path / "r2", method="lookaround"),
                      read_samples(bench))[0].rate is None


@pytest.mark.parametrize("flags, words", [
    (["--rpm", "0"], "--rpm must be > 0"),
    (["--tpm", "-3"], "--tpm must be > 0"),
    (["--gpus-per-worker", "1"], "--gpus-per-worker: only with --executor ray"),
    (["--gpus-per-worker", "-1", "--executor", "ray"], "--gpus-per-worker must be >= 0"),
])
def test_bad_limit_flags_are_one_line(tmp_path, flags, words):
    bench = make_bench(tmp_path / "bench")
    r = CliRunner().invoke(app, ["run", str(bench), "-m", "lookaround", "-o", str(tmp_path / "run"), *flags])
    assert r.exit_code == 2 and words in r.output and "Traceback" not in r.output, r.output
