from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cgb.report.tables import load_run, summaries, table1
from cgb.run.executors import InlineExecutor, LocalExecutor
from cgb.run.runner import RunConfig, run
from cgb.run.store import ResultStore
from tests.run import benchfix
from tests.run.benchfix import FACTORY, SIZE, make_bench

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def bench(tmp_path_factory) -> Path:
    return make_bench(tmp_path_factory.mktemp("bench"))


def _cfg(bench: Path, out: Path, method: str = "lookaround", workers: int = 0, **kw) -> RunConfig:
    return RunConfig(bench=bench, out=out, method=method, perception_factory=FACTORY,
                     workers=workers, render_size=SIZE, **kw)


def _table(out: Path) -> dict[str, tuple]:
    with ResultStore(out / "results.sqlite") as s:
        return {r["sample_id"]: (r["status"], round(r["iou"], 9), r["actions"], round(r["total_s"], 9),
                                 r["pred_box"]) for r in s.rows()}


def _duplicates(out: Path) -> int:
    db = sqlite3.connect(out / "results.sqlite")
    return db.execute("SELECT COUNT(*) - COUNT(DISTINCT sample_id) FROM results").fetchone()[0]


def test_interrupted_run_resumes_to_the_same_table(bench, tmp_path):
    full = tmp_path / "full"
    o = run(_cfg(bench, full), progress=False)
    assert (o.selected, o.done, o.failed) == (6, 6, 0)
    reference = _table(full)
    assert all(v[0] == "ok" and v[2] == 18 for v in reference.values())
    assert any(v[1] > 0.25 for v in reference.values())  # the method does find some targets

    # Same method, interrupted by Ctrl-C (KeyboardInterrupt) on the 4th sample.
    part = tmp_path / "part"
    benchfix.INTERRUPT_AFTER.update(n=3, seen=0)
    method = "tests.run.benchfix:InterruptAfter"
    o = run(_cfg(bench, part, method), progress=False)
    assert o.interrupted and o.done == 3
    assert len(_table(part)) == 3
    benchfix.INTERRUPT_AFTER.update(n=None, seen=0)
    o = run(_cfg(bench, part, method), progress=False)
    assert o.skipped == 3 and o.done == 3 and not o.interrupted
    assert _duplicates(part) == 0
    assert _table(part) == reference
    # Nothing left to do: a third run stores nothing.
    assert run(_cfg(bench, part, method), progress=False).done == 0


def test_failing_sample_is_recorded_and_others_finish(bench, tmp_path):
    out = tmp_path / "run"
    o = run(_cfg(bench, out, "tests.run.benchfix:FailOn", workers=2), progress=False)
    assert (o.done, o.failed) == (6, 1)
    rows = ResultStore(out / "results.sqlite").rows()
    failed = [r for r in rows if r["status"] == "failed"]
    assert len(failed) == 1 and "planned failure" in failed[0]["error"]
    assert "Traceback" in failed[0]["traceback"] and failed[0]["relation"] == "farthest"
    assert failed[0]["actions"] == 1  # the cost spent before the failure is kept
    assert {r["worker"] for r in rows} and all(r["perception"].startswith("oracle") for r in rows)
    # Resume retries the failed sample only (it fails again), without duplicating it.
    o = run(_cfg(bench, out, "tests.run.benchfix:FailOn", workers=0), progress=False)
    assert (o.skipped, o.done, o.failed) == (5, 1, 1)
    assert _duplicates(out) == 0
    s = summaries([load_run(out)])[0].summary
    assert s.n == 6 and s.failed == 1


def test_dead_worker_rebuilds_the_pool(bench, tmp_path):
    out = tmp_path / "run"
    ex = LocalExecutor(2)
    o = run(_cfg(bench, out, "tests.run.benchfix:DieOn", workers=2), executor=ex, progress=False)
    assert o.done == 6 and ex.restarts >= 1
    rows = {r["sample_id"]: r for r in ResultStore(out / "results.sqlite").rows()}
    assert len(rows) == 6
    dead = [r for r in rows.values() if r["status"] == "failed"]
    assert len(dead) == 1 and "worker process died" in dead[0]["error"]
    assert "lamp closest" in [s for s in benchfix.SPECS if s[1] == 13][0][0]


def test_selection_config_and_other_config_refused(bench, tmp_path):
    out = tmp_path / "run"
    o = run(_cfg(bench, out, "noop", samples=["s0001", "s0003"]), executor=InlineExecutor(), progress=False)
    assert o.done == 2 and set(_table(out)) == {"s0001", "s0003"}
    cfg = load_run(out).config
    assert cfg["method"] == "noop" and cfg["config_hash"] and cfg["code_version"]
    assert run(_cfg(bench, out, "noop", limit=3), progress=False).done == 2  # s0000, s0002
    with pytest.raises(ValueError, match="another --out"):
        run(_cfg(bench, out, "noop", seed=5), progress=False)
    with pytest.raises(KeyError, match="nope"):
        run(_cfg(bench, tmp_path / "x", "noop", samples=["nope"]), progress=False)
    t = table1(summaries([load_run(out)]))
    assert t.records()[0]["n"] == 4 and t.records()[0]["C_a"] == 0


def _rows_in(db: Path) -> int:
    if not db.exists():
        return 0
    try:
        return sqlite3.connect(db, timeout=5).execute("SELECT COUNT(*) FROM results").fetchone()[0]
    except sqlite3.OperationalError:
        return 0


def _default_sigint() -> None:
    """A shell without job control starts background jobs with SIGINT ignored (``make test &``
    in a script); the run under test must see Ctrl-C as a terminal user's run does."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.slow
@pytest.mark.parametrize("sig, workers", [(signal.SIGINT, 2), (signal.SIGKILL, 2), (signal.SIGINT, 0)])
def test_cli_killed_mid_run_then_resumed(tmp_path, sig, workers):
    """A Ctrl-C stops the run (exit 130) in worker processes and inline (--workers 0, where
    episodes run on threads: a KeyboardInterrupt in one of those is the method's, see
    test_method_exits), and a kill loses no finished row."""
    bench = make_bench(tmp_path / "bench", repeat=3)  # 18 samples
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "cgb", "run", str(bench), "-m", "tests.run.benchfix:Slow",
           "-o", str(out), "-j", str(workers), "--size", "96x72", "--perception-factory", FACTORY,
           "--quiet", "-O", "seconds=0.4"]
    env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    p = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         start_new_session=True, preexec_fn=_default_sigint)
    db = out / "results.sqlite"
    deadline = time.time() + 60
    while _rows_in(db) < 3 and time.time() < deadline and p.poll() is None:
        time.sleep(0.1)
    assert p.poll() is None, p.stderr.read().decode()[-2000:]
    os.kill(p.pid, sig)
    p.wait(timeout=30)
    if sig == signal.SIGKILL:  # orphaned workers finish their task and exit; don't wait on them
        os.killpg(p.pid, signal.SIGKILL)
    else:
        assert p.returncode == 130
    n_before = _rows_in(db)
    assert 3 <= n_before < 18
    r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert _rows_in(db) == 18 and _duplicates(out) == 0
    assert f"{n_before} already done" in r.stdout or "already done" in r.stdout
