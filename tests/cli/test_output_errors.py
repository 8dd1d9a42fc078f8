"""Output folders that cannot be written, and damaged run stores: one line on stderr, exit 2 (issue 17)."""

from __future__ import annotations

import errno
import json
import shutil

import pytest
from typer.testing import CliRunner

from cgb.cli import app
from cgb.run.store import ResultStore, StoreError
from cgb.scenes.rscan.writer import write_root
from tests.conftest import make_history
from tests.faults import full_dir, readonly_dir
from tests.run.benchfix import make_bench

RUN = ["-m", "lookaround", "-j", "0", "--size", "96x72", "--quiet", "-O", "views=2"]


def one_line_error(r, *fragments: str) -> str:
    """The command failed with exit 2 and a single ``error:`` line naming ``fragments``."""
    assert r.exit_code == 2, (r.exit_code, r.output, r.exception)
    assert r.stderr.startswith("error: ") and r.stderr.count("\n") == 1, r.stderr
    for f in fragments:
        assert f in r.stderr, (f, r.stderr)
    assert "Traceback" not in r.output
    return r.stderr


def invoke(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def scene_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("scenes") / "root"
    write_root(root, [make_history()])
    return root


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    return make_bench(tmp_path_factory.mktemp("bench") / "bench")


@pytest.fixture(scope="module")
def built(scene_root, tmp_path_factory):
    """A real (tiny) benchmark, for ``cgb stats``."""
    out = tmp_path_factory.mktemp("built") / "bench"
    r = invoke("build", scene_root, "--out", out, "--samples", "2", "--memory-size", "64x48", "-q")
    assert r.exit_code == 0, r.output
    return out


@pytest.fixture(scope="module")
def run_dir(bench, tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "run"
    r = invoke("run", bench, "-o", out, *RUN)
    assert r.exit_code == 0, r.output
    return out


def test_out_is_an_existing_file(tmp_path, scene_root, bench, run_dir):
    f = tmp_path / "taken.txt"
    f.write_text("mine")
    one_line_error(invoke("build", scene_root, "--out", f, "-q"), str(f), "exists and is not a folder")
    one_line_error(invoke("run", bench, "-o", f, *RUN), str(f), "not a folder")
    one_line_error(invoke("report", run_dir, "--out", f, "--no-plots"), str(f), "not a folder")
    one_line_error(invoke("synth", "--out", f, "--scenes", "1"), str(f), "not a folder")
    assert f.read_text() == "mine"


@pytest.mark.parametrize("emulate", [False, True], ids=["real", "emulated"])
def test_read_only_output_folders(tmp_path, scene_root, bench, built, emulate):
    with readonly_dir(tmp_path / "ro", emulate=emulate) as (ro, how):
        one_line_error(invoke("build", scene_root, "--out", ro / "b", "-q"), str(ro / "b"), "cannot write there")
        one_line_error(invoke("run", bench, "-o", ro / "r", *RUN), str(ro / "r"), "cannot write there")
        one_line_error(invoke("synth", "--out", ro / "s", "--scenes", "1"), str(ro / "s"))
        assert not any(ro.iterdir()), how
    shutil.copytree(built, tmp_path / "shared")
    with readonly_dir(tmp_path / "shared", emulate=emulate) as (shared, how):
        one_line_error(invoke("stats", shared), str(shared), "--no-figure")
        r = invoke("stats", shared, "--no-figure", "--json")
        assert r.exit_code == 0 and json.loads(r.stdout)["samples"]["total"] >= 1, (how, r.output)


@pytest.mark.parametrize("emulate", [False, True], ids=["real", "emulated"])
def test_report_on_a_read_only_run_folder(tmp_path, run_dir, emulate):
    shutil.copytree(run_dir, tmp_path / "run")
    with readonly_dir(tmp_path / "run", emulate=emulate) as (run, how):
        one_line_error(invoke("report", run, "--no-plots"), str(run / "report"), "pass --out DIR")
        r = invoke("report", run, "--out", tmp_path / "rep", "--no-plots", "--json", "--maps", "0")
        assert r.exit_code == 0, (how, r.output, r.exception)
        assert (tmp_path / "rep").is_dir()


@pytest.mark.parametrize("emulate", [False, True], ids=["real", "emulated"])
def test_full_output_folders(tmp_path, scene_root, bench, emulate):
    with full_dir(tmp_path / "full", emulate=emulate) as (full, how):
        one_line_error(invoke("build", scene_root, "--out", full / "b", "--memory-size", "64x48", "-q"), str(full / "b"))
        shutil.rmtree(full / "b", ignore_errors=True)
        r = invoke("synth", "--out", full / "s", "--scenes", "2")
        one_line_error(r, str(full / "s"))
        assert "No space left on device" in r.stderr, how
        shutil.rmtree(full / "s", ignore_errors=True)
        r = invoke("run", bench, "-o", full / "r", *RUN)
        one_line_error(r, str(full / "r"))
        assert "No space left" in r.stderr or "disk is full" in r.stderr or "disk I/O error" in r.stderr, r.stderr


def test_build_stops_when_the_disk_fills_instead_of_dropping_scans(tmp_path, scene_root, monkeypatch):
    """A full disk is no scan's fault: the build must not go on without that scan's memory."""
    import cgb.memory.writer as memory

    real = memory.save_frame
    calls = {"n": 0}

    def fill_up(folder, frame, fid):
        calls["n"] += 1
        if calls["n"] > 5:
            raise OSError(errno.ENOSPC, "No space left on device", str(folder / f"frame-{fid:06d}.color.jpg"))
        return real(folder, frame, fid)

    monkeypatch.setattr(memory, "save_frame", fill_up)
    r = invoke("build", scene_root, "--out", tmp_path / "b", "--memory-size", "64x48", "-q")
    one_line_error(r, "No space left on device", "frame-0000")
    assert not (tmp_path / "b" / "manifest.json").exists()


def test_stats_figure_on_a_full_disk_names_the_file(built, tmp_path, monkeypatch):
    import cgb.benchmark.stats as stats

    def full(path, data):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(stats, "atomic_write", full)
    one_line_error(invoke("stats", built), "word_frequency.png: No space left on device")


@pytest.mark.parametrize("damage", ["random", "truncated", "malformed"])
def test_report_and_run_on_a_corrupt_store(tmp_path, bench, run_dir, damage):
    shutil.copytree(run_dir, tmp_path / "run")
    db = tmp_path / "run" / "results.sqlite"
    raw = db.read_bytes()
    if damage == "random":
        db.write_bytes(bytes((i * 7919) % 251 for i in range(3000)))
    elif damage == "truncated":
        db.write_bytes(raw[: len(raw) // 3 + 100])
    else:
        db.write_bytes(raw[:4096] + b"\xff" * (len(raw) - 4096))
    one_line_error(invoke("report", tmp_path / "run", "--no-plots"), str(db))
    one_line_error(invoke("run", bench, "-o", tmp_path / "run", *RUN), str(db))


def test_store_names_its_file_when_a_write_fails(tmp_path, monkeypatch):
    store = ResultStore(tmp_path / "results.sqlite")
    row = {"sample_id": "s1", "method": "m", "perception": "p", "config_hash": "h", "status": "ok"}
    assert store.put(row)
    store._db.execute("PRAGMA query_only = ON")  # every later write fails inside SQLite
    with pytest.raises(StoreError, match=r"results.sqlite: cannot store the row of sample s2"):
        store.put({**row, "sample_id": "s2"})
    store.close()
    with ResultStore(tmp_path / "results.sqlite", readonly=True) as ro:
        assert [r["sample_id"] for r in ro.rows()] == ["s1"]
    with pytest.raises(StoreError, match="no results store"):
        ResultStore(tmp_path / "nope.sqlite", readonly=True)


def test_run_stops_when_the_store_cannot_be_written(tmp_path, bench, monkeypatch):
    """Disk full after the first row: the run ends with one line instead of recording every sample failed."""
    real = ResultStore.put
    calls = {"n": 0}

    def put(self, row):
        calls["n"] += 1
        if calls["n"] > 1 and row["status"] == "ok":  # a nearly full disk: a short failure row would fit
            raise StoreError(f"{self.path}: cannot store the row of sample {row['sample_id']} (database or disk "
                             "is full)")
        return real(self, row)

    monkeypatch.setattr(ResultStore, "put", put)
    one_line_error(invoke("run", bench, "-o", tmp_path / "r", *RUN), "results.sqlite", "disk is full")
    monkeypatch.undo()
    with ResultStore(tmp_path / "r" / "results.sqlite", readonly=True) as s:
        rows = s.rows()
    assert len(rows) == 1 and rows[0]["status"] == "ok"


def test_os_errors_of_any_command_are_one_line_and_a_closed_pipe_is_quiet():
    import typer

    from cgb.cli._common import one_line_os_errors

    app_ = typer.Typer()
    what = {"error": OSError(errno.EACCES, "Permission denied", "/data/x.bin")}

    @app_.command()
    def go() -> None:
        raise what["error"]

    app_.registered_commands[0].callback = one_line_os_errors(app_.registered_commands[0].callback)
    r = CliRunner().invoke(app_, [])
    assert r.exit_code == 2 and r.stderr == "error: /data/x.bin: Permission denied\n"
    what["error"] = BrokenPipeError(errno.EPIPE, "Broken pipe")
    r = CliRunner().invoke(app_, [])
    assert r.exit_code == 141 and r.stderr == ""


def test_out_dash_is_refused_where_stdout_cannot_take_the_output(tmp_path, scene_root, bench, run_dir, monkeypatch):
    """``--out -`` is stdout (``cgb export``); a folder or an image cannot go there: one line, no folder ``-``."""
    monkeypatch.chdir(tmp_path)
    scan = make_history().reference.id
    for args, what in [
        (["build", scene_root, "--out", "-", "-q"], "a folder"),
        (["run", bench, "-o", "-", *RUN], "a folder"),
        (["report", run_dir, "--out", "-"], "a folder"),
        (["synth", "--out", "-", "--scenes", "1"], "a folder"),
        (["memory", scene_root, scan, "--out", "-", "-q"], "a folder"),
        (["demo", "--out", "-", "--quick"], "a folder"),
        (["render", scene_root, scan, "--out", "-", "-q"], "a PNG image"),
    ]:
        one_line_error(invoke(*args), "--out -: stdout cannot take " + what)
    assert list(tmp_path.iterdir()) == []
