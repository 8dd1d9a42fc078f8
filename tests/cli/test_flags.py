"""One flag vocabulary: bad numbers are one line naming the flag (exit 2), old spellings still work."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cgb.cli import app
from tests.run.benchfix import make_bench

ROOT = Path(__file__).resolve().parents[2]


def one_line(r, *fragments: str) -> str:
    assert r.exit_code == 2, r.output
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    for f in fragments:
        assert f in lines[0], lines[0]
    return lines[0]


@pytest.mark.parametrize("args,flag", [
    (["build", "R", "--out", "B", "--samples", "-5"], "--samples"),
    (["build", "R", "--out", "B", "--samples", "0"], "--samples"),
    (["build", "R", "--out", "B", "--per-relation", "closest=0"], "--per-relation"),
    (["build", "R", "--out", "B", "--per-relation", "0"], "--per-relation"),
    (["build", "R", "--out", "B", "--workers", "0"], "--workers"),
    (["build", "R", "--out", "B", "--workers", "-3"], "--workers"),
    (["build", "R", "--out", "B", "--seed", "-1"], "--seed"),
    (["build", "R"], "--out"),
    (["run", "B", "-m", "mcg", "-o", "O", "--budget", "-1"], "--budget"),
    (["run", "B", "-m", "mcg", "-o", "O", "--limit", "-1"], "--limit"),
    (["run", "B", "-m", "mcg", "-o", "O", "--limit", "0"], "--limit"),
    (["run", "B", "-m", "mcg", "-o", "O", "--workers", "-2"], "--workers"),
    (["run", "B", "-m", "mcg", "-o", "O", "--executor", "slurm"], "--executor"),
    (["synth", "--out", "S", "--seed", "-5"], "--seed"),
    (["synth", "--out", "S", "--scenes", "0"], "--scenes"),
    (["synth", "--out", "S", "--rescans", "10"], "--rescans"),
    (["synth", "--out", "S", "--kind", "garage"], "--kind"),
    (["render", "R", "scan", "--out", "r.txt"], ".png"),
    (["render", "R", "scan", "--width", "100000"], "--width"),
    (["render", "R", "scan", "--height", "4"], "--height"),
    (["memory", "R", "scan", "--out", "M", "--width", "100000"], "--width"),
    (["memory", "R", "scan", "--out", "M", "--memory", "painted"], "--memory"),
    (["demo", "--workers", "0"], "--workers"),
    (["stats", "B", "--top-words", "0"], "--top-words"),
])
def test_bad_numbers_and_choices_are_one_line(args, flag, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # nothing may be written anyway
    one_line(CliRunner().invoke(app, args), flag)
    assert not any(tmp_path.iterdir())


def test_limit_minus_one_no_longer_drops_the_last_sample(tmp_path):
    from cgb.run.runner import read_samples, select

    bench = make_bench(tmp_path / "b", memory_frames=0)
    samples = read_samples(bench)
    assert len(select(samples, None, 6)) == 6
    with pytest.raises(ValueError, match="limit"):
        select(samples, None, -1)


def test_usage_errors_of_the_console_script_are_one_line():
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), str(ROOT)])}
    for args, fragment in ((["run", "B", "--limit", "abc"], "--limit"), (["bogus"], "bogus"),
                           (["run", "B", "--nope"], "--nope")):
        p = subprocess.run([sys.executable, "-m", "cgb", *args], capture_output=True, text=True, env=env,
                           timeout=120)
        assert p.returncode == 2, p.stderr
        lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("error: ") and fragment in lines[0], p.stderr
    p = subprocess.run([sys.executable, "-m", "cgb", "--version"], capture_output=True, text=True, env=env,
                       timeout=120)
    import cgb

    assert p.returncode == 0 and p.stdout.strip() == f"cgb {cgb.__version__}"


def test_help_shows_the_choices():
    from cgb.perception.oracle.noise import PRESETS
    from cgb.scenes.synthetic.rooms import KINDS

    run_help = CliRunner().invoke(app, ["run", "--help"], env={"COLUMNS": "200"}).stdout
    for text in ("local | ray", "rendered | real", "single | ring | ring+filter", "low | high",
                 "--sample-ids", "--limit", "--quiet", "--fail-fast", "--image-detail", "mcg | wg | crg | mog"):
        assert text in run_help, text
    for preset in PRESETS:
        assert preset in run_help.split("--noise", 1)[1].split("--", 1)[0], preset
    assert "--no-progress" not in run_help and "--detail " not in run_help  # old spellings are hidden
    synth_help = CliRunner().invoke(app, ["synth", "--help"], env={"COLUMNS": "200"}).stdout
    assert "--mesh-detail" in synth_help and all(k in synth_help for k in KINDS)
    build_help = CliRunner().invoke(app, ["build", "--help"], env={"COLUMNS": "200"}).stdout
    assert "--out" in build_help and "rendered | real" in build_help


def test_old_spellings_work_with_a_deprecation_line(tmp_path):
    r = CliRunner().invoke(app, ["synth", "--out", str(tmp_path / "s"), "--scenes", "1", "--detail", "1",
                                 "--rescans", "1", "--json"])
    assert r.exit_code == 0, r.output
    assert "--detail is deprecated" in r.stderr and "--mesh-detail" in r.stderr
    assert json.loads(r.stdout)["scenes"] == 1
    r = CliRunner().invoke(app, ["synth", "--out", str(tmp_path / "t"), "--detail", "1", "--mesh-detail", "2"])
    one_line(r, "--mesh-detail")

    r = CliRunner().invoke(app, ["build", str(tmp_path / "R"), str(tmp_path / "B"), "--samples", "0"])
    assert r.exit_code == 2 and "positional OUT is deprecated" in r.stderr and "--samples" in r.stderr

    bench = make_bench(tmp_path / "b")
    base = ["run", str(bench), "-m", "lookaround", "-j", "0", "--size", "96x72", "-O", "views=2", "--json",
            "--perception-factory", "tests.run.benchfix:oracle_perception"]
    r = CliRunner().invoke(app, [*base, "-o", str(tmp_path / "r1"), "--samples", "s0000,s0001", "--no-progress"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["selected"] == 2
    assert "--samples is deprecated" in r.stderr and "--no-progress is deprecated" in r.stderr
    r = CliRunner().invoke(app, [*base, "-o", str(tmp_path / "r2"), "--sample-ids", "s0000", "--quiet"])
    assert r.exit_code == 0 and json.loads(r.stdout)["selected"] == 1 and not r.stderr.strip()
