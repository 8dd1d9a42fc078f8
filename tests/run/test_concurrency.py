"""Many episodes in flight, time budgets, fatal errors and worker deaths, against a real local server."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cgb.perception.cache import ResponseCache
from cgb.run.executors import InlineExecutor, LocalExecutor
from cgb.run.runner import RunAborted, RunConfig, make_tasks, read_samples, run
from cgb.run.store import ResultStore
from tests.perception.fake_openai import FakeOpenAIServer, by_kind, error_body, fault
from tests.run.benchfix import SIZE, make_bench

ROOT = Path(__file__).resolve().parents[2]
FACTORY = "tests.run.benchfix:openai_perception"
SECRET = "sk-test-RUNNER-SECRET-42"
REPLIES = {"query_classification": '{"verifiable": false}', "relation_parsing": '{"reasoning": "near"}'}


@pytest.fixture(autouse=True)
def _key(monkeypatch) -> None:
    monkeypatch.setenv("OPENAI_API_KEY", SECRET)


@pytest.fixture(scope="module")
def bench(tmp_path_factory) -> Path:
    return make_bench(tmp_path_factory.mktemp("bench"), repeat=4)  # 24 samples, 6 distinct queries


class Slow:
    """A responder answering by kind after ``latency`` s, counting requests in flight."""

    def __init__(self, latency: float) -> None:
        self.latency, self.now, self.peak = latency, 0, 0
        self.lock = threading.Lock()
        self.inner = by_kind(REPLIES)

    def __call__(self, body):
        with self.lock:
            self.now += 1
            self.peak = max(self.peak, self.now)
        try:
            time.sleep(self.latency)
            return self.inner(body)
        finally:
            with self.lock:
                self.now -= 1


def _cfg(bench: Path, out: Path, server_url: str, cache: Path | None, method: str = "tests.run.benchfix:AskTwice",
         **kw) -> RunConfig:
    perception = {"base_url": server_url, "cache": None if cache is None else str(cache), **kw.pop("vlm", {})}
    return RunConfig(bench=bench, out=out, method=method, perception=perception, perception_factory=FACTORY,
                     render_size=SIZE, **kw)


def _rows(out: Path) -> list[dict]:
    return ResultStore(out / "results.sqlite").rows()


def test_many_episodes_in_flight_lose_and_duplicate_nothing(bench, tmp_path):
    db = tmp_path / "vlm.sqlite"
    slow = Slow(0.3)
    with FakeOpenAIServer(slow) as server:
        cfg = _cfg(bench, tmp_path / "run", server.base_url, db, workers=2, concurrency=6)
        o = run(cfg, progress=False)
        n_requests, url = len(server.requests), server.base_url
    assert (o.done, o.failed) == (24, 0)
    rows = _rows(tmp_path / "run")
    assert sorted(r["sample_id"] for r in rows) == sorted({r["sample_id"] for r in rows}) and len(rows) == 24
    assert slow.peak > 2  # more calls in flight than worker processes
    assert all(r["vlm_calls"] == 2 for r in rows)
    assert {(e["kind"], e["raw"]) for r in rows for e in r["trace"]["events"]} == {
        ("query_classification", REPLIES["query_classification"]), ("relation_parsing", REPLIES["relation_parsing"])}
    # The cache holds one row per distinct question, whatever raced.
    assert len(ResponseCache(db)) == 12 <= n_requests <= 48
    con = sqlite3.connect(db)
    assert con.execute("SELECT COUNT(*) FROM responses WHERE text = ''").fetchone()[0] == 0

    # A rerun with the server gone answers everything from the cache, with the same results.
    o = run(_cfg(bench, tmp_path / "again", url, db, workers=0, concurrency=4), progress=False)
    assert (o.done, o.failed) == (24, 0)
    again = {r["sample_id"]: r["trace"]["events"] for r in _rows(tmp_path / "again")}
    assert again == {r["sample_id"]: r["trace"]["events"] for r in rows}
    assert all(r["cost_usd"] == 0 for r in _rows(tmp_path / "again"))

    # Resume of the first run: nothing left to do.
    assert run(cfg, progress=False).done == 0


def test_workers_share_the_episodes_in_flight_evenly(bench, tmp_path):
    """24 samples, 2 workers, room for 16 each: 12 and 12 (the first worker took 16 before)."""
    with FakeOpenAIServer(Slow(0.2)) as server:
        o = run(_cfg(bench, tmp_path / "run", server.base_url, None, workers=2, concurrency=16), progress=False)
    assert (o.done, o.failed) == (24, 0)
    per_worker: dict[str, list[str]] = {}
    for r in _rows(tmp_path / "run"):
        per_worker.setdefault(r["worker"], []).append(r["sample_id"])
    assert sorted(len(v) for v in per_worker.values()) == [12, 12]
    # Each worker ran one contiguous half of the task order (grouped by scene), not every
    # other sample: its scenes, renderers and memories are loaded by it alone.
    order = [t.sample["sample_id"] for t in make_tasks(_cfg(bench, tmp_path / "x", "", None),
                                                        read_samples(bench))]
    assert sorted(sorted(v) for v in per_worker.values()) == sorted([sorted(order[:12]), sorted(order[12:])])


def test_each_worker_starts_on_its_own_half_of_the_tasks(bench, tmp_path):
    """With room for 2 each, worker A runs tasks 0 and 1, worker B 12 and 13 (before: 2 and 3)."""
    with FakeOpenAIServer(Slow(0.05)) as server:
        o = run(_cfg(bench, tmp_path / "run", server.base_url, None, workers=2, concurrency=2), progress=False)
    assert (o.done, o.failed) == (24, 0)
    worker = {r["sample_id"]: r["worker"] for r in _rows(tmp_path / "run")}
    order = [t.sample["sample_id"] for t in make_tasks(_cfg(bench, tmp_path / "x", "", None),
                                                        read_samples(bench))]
    assert worker[order[0]] == worker[order[1]] != worker[order[12]] == worker[order[13]]
    mine = sum(worker[i] == worker[order[0]] for i in order[:12])
    assert mine >= 8  # the first half stays mostly with its worker (the other may take a few from its back)


def test_failed_rows_record_the_usage_of_their_calls(bench, tmp_path):
    with FakeOpenAIServer(by_kind(REPLIES)) as server:
        cfg = _cfg(bench, tmp_path / "run", server.base_url, None, method="tests.run.benchfix:AskTwice",
                   workers=0, samples=["s0000", "s0001"], method_options={"fail": True})
        o = run(cfg, progress=False)
    assert (o.done, o.failed) == (2, 2)
    for r in _rows(tmp_path / "run"):
        assert r["status"] == "failed" and "planned failure" in r["error"]
        assert (r["vlm_calls"], r["prompt_tokens"], r["completion_tokens"]) == (2, 200, 40)
        assert r["cost_usd"] == pytest.approx(2 * (100 * 2.0 + 20 * 8.0) / 1e6)
        assert r["timings"]["vlm_s"] > 0


def test_hung_server_is_bounded_by_the_sample_timeout(bench, tmp_path):
    with FakeOpenAIServer(lambda body: fault("hang", seconds=30)) as server:
        cfg = _cfg(bench, tmp_path / "run", server.base_url, None, workers=0, samples=["s0000", "s0001"],
                   sample_timeout=0.8, vlm={"timeout": 60, "retries": 4})
        o = run(cfg, progress=False)
    assert (o.done, o.failed) == (2, 2)
    for r in _rows(tmp_path / "run"):
        assert "SampleTimeout" in r["error"] and "0.8 s" in r["error"]


def test_request_timeout_of_the_run_applies(bench, tmp_path):
    with FakeOpenAIServer(lambda body: fault("hang", seconds=30)) as server:
        cfg = _cfg(bench, tmp_path / "run", server.base_url, None, workers=0, samples=["s0000"],
                   request_timeout=0.2, vlm={"timeout": 60, "retries": 1})
        o = run(cfg, progress=False)
        assert len(server.requests) == 2
    (r,) = _rows(tmp_path / "run")
    assert o.failed == 1 and "timeout after 0.2 s" in r["error"]


def test_episode_stuck_in_its_own_code_is_given_up(bench, tmp_path):
    cfg = RunConfig(bench=bench, out=tmp_path / "run", method="tests.run.benchfix:Sleeper",
                    perception_factory="tests.run.benchfix:oracle_perception", render_size=SIZE,
                    samples=["s0000", "s0001", "s0002"], sample_timeout=0.2, method_options={"seconds": 3.0})
    o = run(cfg, executor=InlineExecutor(concurrency=3, grace=0.2), progress=False)
    assert (o.done, o.failed) == (3, 3)
    assert all("given up" in r["error"] for r in _rows(tmp_path / "run"))


@pytest.mark.parametrize("status", [401, 403])
def test_refused_key_stops_the_run_with_one_line(bench, tmp_path, status):
    with FakeOpenAIServer(lambda body: error_body(status, f"bad key {SECRET}")) as server:
        cfg = _cfg(bench, tmp_path / "run", server.base_url, None, workers=0, concurrency=2)
        with pytest.raises(RunAborted, match=f"HTTP {status}") as info:
            run(cfg, progress=False)
        assert len(server.requests) <= 3  # not one per sample
    assert 1 <= info.value.outcome.done <= 2 and SECRET not in str(info.value)
    # The CLI says it in one line and exits 2.
    from cgb.cli import app

    with FakeOpenAIServer(lambda body: error_body(status, "nope")) as server:
        res = CliRunner().invoke(app, [
            "run", str(bench), "-m", "tests.run.benchfix:AskTwice", "-o", str(tmp_path / "cli"), "-j", "0",
            "--size", "96x72", "--quiet",
            "--vlm", "openai", "--base-url", server.base_url, "--vlm-cache", "off"])
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and f"HTTP {status}" in lines[0] and "stopped" in lines[0]


def test_dead_worker_samples_are_retried_once(tmp_path):
    """With 3 episodes per worker, the one sample that kills its worker fails; the others it took down rerun."""
    bench = make_bench(tmp_path / "bench", repeat=2)  # 12 samples, 2 of them kill their worker
    out = tmp_path / "run"
    ex = LocalExecutor(2, concurrency=3)
    cfg = RunConfig(bench=bench, out=out, method="tests.run.benchfix:DieOn", render_size=SIZE,
                    perception_factory="tests.run.benchfix:oracle_perception", workers=2, concurrency=3)
    o = run(cfg, executor=ex, progress=False)
    rows = _rows(out)
    assert o.done == 12 and len(rows) == 12 and ex.restarts >= 2
    dead = [r for r in rows if r["status"] == "failed"]
    assert len(dead) == 2  # the 2 copies of the lamp-closest query, each tried twice
    assert all("worker process died" in r["error"] and "tried 2 times" in r["error"] for r in dead)


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_workers_exit_when_the_run_dies(tmp_path, sig):
    bench = make_bench(tmp_path / "bench", repeat=3)
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "cgb", "run", str(bench), "-m", "tests.run.benchfix:Sleeper",
           "-o", str(out), "-j", "2", "-c", "2", "--size", "96x72", "--quiet",
           "--perception-factory", "tests.run.benchfix:oracle_perception", "-O", "seconds=30"]
    env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    p = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.time() + 60
        workers: list[int] = []
        while time.time() < deadline and p.poll() is None:
            workers = [c for c in _children(p.pid) if "cgb-worker" in _cmdline(c) or "multiprocessing" in _cmdline(c)]
            if len(workers) >= 2:
                break
            time.sleep(0.2)
        assert len(workers) >= 2, p.stderr.read().decode()[-2000:] if p.poll() is not None else "no workers"
        time.sleep(1.0)  # let them start their episodes
        os.kill(p.pid, sig)
        p.wait(timeout=30)
        deadline = time.time() + 20
        while time.time() < deadline and any(_alive(w) for w in workers):
            time.sleep(0.2)
        assert not any(_alive(w) for w in workers)
        if sig == signal.SIGTERM:
            assert p.returncode == 130
            assert json.loads((out / "config.json").read_text())["concurrency"] == 2
    finally:
        if p.poll() is None:
            p.kill()


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""
