"""``sys.exit()`` and ``KeyboardInterrupt`` inside a method fail its sample; a Ctrl-C still stops the run
(issue 25, item 4)."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

import cgb
from cgb.cli import app
from cgb.run.runner import RunConfig, run
from cgb.run.store import ResultStore
from tests.run.benchfix import FACTORY, SIZE, make_bench

METHOD = "tests.run.benchfix:Quit"


@pytest.fixture(scope="module")
def bench(tmp_path_factory) -> Path:
    return make_bench(tmp_path_factory.mktemp("bench"))


@pytest.mark.parametrize("workers", [0, 1])
@pytest.mark.parametrize("how, code, reason", [
    ("exit", None, "SystemExit: sys.exit(None) was called inside the episode"),
    ("exit", 3, "SystemExit: sys.exit(3) was called inside the episode"),
    ("interrupt", None, "KeyboardInterrupt: raised inside the episode"),
])
def test_exit_or_interrupt_in_a_method_is_a_recorded_failure(bench, tmp_path, capfd, workers, how, code, reason):
    out = tmp_path / "run"
    cfg = RunConfig(bench=bench, out=out, method=METHOD, method_options={"how": how, "code": code},
                    perception_factory=FACTORY, workers=workers, render_size=SIZE)
    o = run(cfg, progress=False)
    assert (o.done, o.failed, o.interrupted) == (6, 1, False)
    rows = ResultStore(out / "results.sqlite").rows()
    (failed,) = [r for r in rows if r["status"] == "failed"]
    assert failed["relation"] == "farthest" and failed["error"].startswith(reason), failed["error"]
    assert "worker process died" not in failed["error"] and "benchfix.py" in failed["traceback"]
    assert failed["actions"] == 1  # the look before the exit is kept
    assert "Traceback" not in capfd.readouterr().err  # no worker traceback on the run's stderr


def test_cli_run_prints_the_failure_and_exits_1(bench, tmp_path):
    r = CliRunner().invoke(app, ["run", str(bench), "-m", METHOD, "-o", str(tmp_path / "run"), "-j", "0",
                                 "--size", "96x72", "--perception-factory", FACTORY, "--quiet"])
    assert r.exit_code == 1, r.output  # before: exit 0, nothing stored or printed
    assert "SystemExit: sys.exit(None) was called" in r.output and "1 of 6 samples failed: 1 SystemExit" in r.output


def test_evaluate_records_sys_exit_as_a_failure(bench, tmp_path):
    res = cgb.evaluate(METHOD, bench, out=tmp_path / "run", size=SIZE, method_options={"how": "exit"})
    assert len(res) == 6 and [r["error_kind"] for r in res if r["status"] != "ok"] == ["SystemExit"]
