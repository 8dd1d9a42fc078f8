"""Processes a method starts and leaves running end with the run (issue 25, item 5)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from cgb.run.runner import RunConfig, run
from tests.run.benchfix import FACTORY, SIZE, make_bench

ROOT = Path(__file__).resolve().parents[2]
METHOD = "tests.run.benchfix:Spawner"


@pytest.fixture(scope="module")
def bench(tmp_path_factory) -> Path:
    return make_bench(tmp_path_factory.mktemp("bench"))


def _alive(pid: int) -> bool:
    """Running (a zombie waiting for a parent that never reaps it is not)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rindex(")") + 2] != "Z"


def _pids(pidfile: Path) -> list[int]:
    return [int(x) for x in pidfile.read_text().split()] if pidfile.is_file() else []


@pytest.fixture
def pidfile(tmp_path):
    path = tmp_path / "pids.txt"
    yield path
    for pid in _pids(path):  # never leave a sleep behind, whatever the test found
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass


@pytest.mark.skipif(not Path("/proc/self/stat").is_file(), reason="reads the process table from /proc")
@pytest.mark.parametrize("workers, how", [(0, "popen"), (0, "session"), (1, "popen"), (1, "session"),
                                          (2, "fork")])
def test_processes_a_method_left_running_end_with_the_run(bench, tmp_path, pidfile, workers, how):
    cfg = RunConfig(bench=bench, out=tmp_path / "run", method=METHOD, workers=workers, render_size=SIZE,
                    perception_factory=FACTORY, method_options={"pidfile": str(pidfile), "how": how}, limit=3)
    o = run(cfg, progress=False)
    assert (o.done, o.failed) == (3, 0)
    pids = _pids(pidfile)
    assert len(pids) == 3 and not [p for p in pids if _alive(p)]


@pytest.mark.parametrize("workers", [0, 1])
def test_cgb_run_returns_when_its_output_pipes_would_be_held(bench, tmp_path, pidfile, workers):
    """Before: `cgb run` exited, but its output pipes stayed open in the sleeps (300 s)."""
    cmd = [sys.executable, "-m", "cgb", "run", str(bench), "-m", METHOD, "-o", str(tmp_path / "run"),
           "-j", str(workers), "--size", "96x72", "--perception-factory", FACTORY, "--quiet", "--limit", "2",
           "-O", f"pidfile={pidfile}"]
    env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "2 run (0 failed)" in r.stdout
    pids = _pids(pidfile)
    assert len(pids) == 2 and not [p for p in pids if _alive(p)]
