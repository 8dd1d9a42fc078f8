"""A run folder holds the results of one benchmark, one method version and one code version (issue 25, item 2)."""

from __future__ import annotations

import json
import re
import shutil
from collections import Counter
from pathlib import Path

import pytest
from typer.testing import CliRunner

import cgb
from cgb.cli import app
from cgb.report.tables import load_run
from cgb.run import identity, runner
from cgb.run.identity import MixedRun, method_version
from cgb.run.provenance import bench_hash, report_provenance
from cgb.run.runner import RunConfig, run
from cgb.run.store import ResultStore
from tests.run.benchfix import FACTORY, SIZE, make_bench

METHOD_SOURCE = '''
from cgb.methods.base import Prediction, Trace

VIEWS = {views}


class Looker:
    name = "looker"

    def __init__(self, perception):
        pass

    def run(self, env):
        for i in range(VIEWS):
            env.observe(env.start_pose.yawed(0.3 * i))
        return Prediction(None, Trace())
'''


@pytest.fixture(scope="module")
def bench(tmp_path_factory) -> Path:
    return make_bench(tmp_path_factory.mktemp("bench"))


def _cfg(bench: Path, out: Path, method: str = "noop", **kw) -> RunConfig:
    kw.setdefault("workers", 0)
    return RunConfig(bench=bench, out=out, method=method, perception_factory=FACTORY, render_size=SIZE, **kw)


def _rows(out: Path) -> list[dict]:
    with ResultStore(out / "results.sqlite") as s:
        return s.rows()


def _moved_copy(bench: Path, dest: Path, dx: float = 5.0) -> Path:
    """The benchmark rebuilt with the same sample ids, every target moved ``dx`` metres along x."""
    shutil.copytree(bench, dest)
    lines = []
    for line in (dest / "samples.jsonl").read_text().splitlines():
        d = json.loads(line)
        d["gt_box"][0] += dx
        lines.append(json.dumps(d))
    (dest / "samples.jsonl").write_text("\n".join(lines) + "\n")
    return dest


def test_a_rebuilt_benchmark_with_moved_targets_is_refused(bench, tmp_path):
    out = tmp_path / "run"
    assert run(_cfg(bench, out), progress=False).done == 6
    moved = _moved_copy(bench, tmp_path / "moved")
    old, new = bench_hash(bench), bench_hash(moved)
    assert old != new
    with pytest.raises(MixedRun) as e:  # before: "0 run, 6 already done", the old IoUs under the new hash
        run(_cfg(moved, out), progress=False)
    msg = str(e.value)
    assert "\n" not in msg and old in msg and new in msg and str(moved) in msg and "--allow-mixed" in msg
    assert len(_rows(out)) == 6 and json.loads((out / "config.json").read_text())["bench_hash"] == old


def test_a_benchmark_of_another_seed_is_refused_on_the_cli(bench, tmp_path):
    other = make_bench(tmp_path / "other")
    manifest = json.loads((other / "manifest.json").read_text())
    (other / "manifest.json").write_text(json.dumps({**manifest, "seed": 7}))
    out = tmp_path / "run"
    args = ["-m", "noop", "-o", str(out), "-j", "0", "--size", "96x72", "--perception-factory", FACTORY, "--quiet"]
    assert CliRunner().invoke(app, ["run", str(bench), *args]).exit_code == 0
    r = CliRunner().invoke(app, ["run", str(other), *args])
    assert r.exit_code == 2, r.output
    line = r.output.strip()
    assert "\n" not in line and bench_hash(bench) in line and bench_hash(other) in line, line
    # --allow-mixed adds the other benchmark's rows; the mixture is recorded and reported.
    r = CliRunner().invoke(app, ["run", str(other), *args, "--allow-mixed", "--limit", "1"])
    assert r.exit_code == 0, r.output


def _method_file(path: Path, views: int) -> str:
    path.write_text(METHOD_SOURCE.format(views=views))
    return f"{path}:Looker"


def test_a_user_method_whose_source_changed_is_refused_then_allowed(bench, tmp_path):
    spec = _method_file(tmp_path / "looker.py", 1)
    out = tmp_path / "run"
    first = method_version(spec)
    assert first.startswith("sha256:") and first.endswith("looker.py")
    assert run(_cfg(bench, out, spec, limit=3), progress=False).done == 3
    _method_file(tmp_path / "looker.py", 2)
    second = method_version(spec)
    assert second != first
    with pytest.raises(MixedRun, match=f"method .*{first[:19]}.*now {second[:19]}"):
        run(_cfg(bench, out, spec), progress=False)  # before: "3 already done", the new code resumed the old
    o = run(_cfg(bench, out, spec, allow_mixed=True), progress=False)
    assert (o.skipped, o.done, o.failed) == (3, 3, 0)
    rows = _rows(out)
    by_version: dict[str, list[int]] = {}
    for r in rows:
        by_version.setdefault(r["method_version"], []).append(r["actions"])
    assert by_version == {first: [1, 1, 1], second: [2, 2, 2]}  # the edited file ran, not the first import
    assert [r["allow_mixed"] for r in rows].count(1) == 3
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["allow_mixed"] is True and cfg["method_version"] == second
    assert cfg["mixed"][0]["method_version"] == first and "method" in cfg["mixed"][0]["differences"][0]
    (line,) = report_provenance([load_run(out)])
    assert "MIXED: rows of 2 method versions" in line
    # The folder's identity is now the new one: resuming it again needs no flag.
    assert run(_cfg(bench, out, spec), progress=False).skipped == 6


def test_a_resumed_run_after_an_upgrade_is_refused(bench, tmp_path, monkeypatch):
    out = tmp_path / "run"
    assert run(_cfg(bench, out, limit=2), progress=False).done == 2
    before = runner.code_version()
    monkeypatch.setattr(identity, "code_version", lambda: "9.9.9+elsewhere")
    with pytest.raises(MixedRun, match=re.escape(f"code version {before}, now 9.9.9+elsewhere")):
        run(_cfg(bench, out), progress=False)
    assert run(_cfg(bench, out, allow_mixed=True), progress=False).done == 4
    versions = Counter(r["code_version"] for r in _rows(out))
    assert versions == {before: 2, "9.9.9+elsewhere": 4}


def test_another_commit_of_the_same_release_resumes_and_is_recorded(bench, tmp_path, monkeypatch):
    out = tmp_path / "run"
    assert run(_cfg(bench, out, limit=2), progress=False).done == 2
    before = runner.code_version()
    other = f"{cgb.__version__}+0ther00"
    monkeypatch.setattr(identity, "code_version", lambda: other)
    assert run(_cfg(bench, out), progress=False).done == 4  # a developer's next commit: no refusal
    assert Counter(r["code_version"] for r in _rows(out)) == {before: 2, other: 4}
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["code_versions"] == [before, other] and cfg["mixed"] == []
    (line,) = report_provenance([load_run(out)])
    assert f"rows of 2 code versions ({', '.join(sorted([before, other]))})" in line
    assert "--allow-mixed" not in line


def test_rows_carry_code_package_benchmark_and_method_versions(bench, tmp_path):
    run(_cfg(bench, tmp_path / "a", "lookaround", limit=2), progress=False)
    run(_cfg(bench, tmp_path / "b", "tests.run.benchfix:FailOn", limit=2, workers=1), progress=False)
    rows = _rows(tmp_path / "a") + _rows(tmp_path / "b")
    assert len(rows) == 4
    for r in rows:
        assert r["code_version"] == runner.code_version() and r["code_version"].startswith(cgb.__version__)
        assert r["packages"]["cgb"] == cgb.__version__ and "numpy" in r["packages"]
        assert r["bench_hash"] == bench_hash(bench) and r["allow_mixed"] == 0
    built_in = {r["method_version"] for r in rows if r["method"] == "lookaround"}
    user = {r["method_version"] for r in rows if r["method"] != "lookaround"}
    assert built_in == {f"cgb {cgb.__version__}"} and user == {method_version("tests.run.benchfix:FailOn")}
    assert next(iter(user)).endswith("benchfix.py")


def test_evaluate_refuses_a_folder_of_another_benchmark(bench, tmp_path):
    out = tmp_path / "run"
    cgb.evaluate("noop", bench, out=out, size=SIZE, limit=1)
    moved = _moved_copy(bench, tmp_path / "moved")
    with pytest.raises(MixedRun):
        cgb.evaluate("noop", moved, out=out, size=SIZE, limit=1)
    res = cgb.evaluate("noop", moved, out=out, size=SIZE, limit=2, allow_mixed=True)
    assert len(res) == 2


def test_an_old_store_gains_the_identity_columns(tmp_path):
    import sqlite3

    db = tmp_path / "results.sqlite"
    con = sqlite3.connect(db)
    con.execute("CREATE TABLE results (sample_id TEXT NOT NULL, method TEXT NOT NULL, perception TEXT NOT NULL, "
                "config_hash TEXT NOT NULL, status TEXT NOT NULL, iou REAL, "
                "UNIQUE (sample_id, method, perception, config_hash))")
    con.execute("INSERT INTO results VALUES ('a', 'noop', 'oracle', 'h', 'ok', 0.5)")
    con.commit()
    con.close()
    with ResultStore(db, readonly=True) as s:
        (old,) = s.rows()
    assert old["iou"] == 0.5 and old.get("code_version") is None
    with ResultStore(db) as s:
        s.put({"sample_id": "b", "method": "noop", "perception": "oracle", "config_hash": "h", "status": "ok",
               "iou": 0.0, "code_version": "x", "packages": {"cgb": "0"}})
        rows = {r["sample_id"]: r for r in s.rows()}
    assert rows["a"]["code_version"] is None and rows["b"]["packages"] == {"cgb": "0"}
