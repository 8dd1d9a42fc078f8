"""``cgb export``: one row per sample with parsed boxes, costs, module outcomes and errors."""

from __future__ import annotations

import csv
import io
import json
import sys

import pytest
from typer.testing import CliRunner

from cgb.cli import app
from cgb.run.runner import RunConfig, run
from tests.run.benchfix import FACTORY, SIZE, make_bench


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("export")
    bench = make_bench(tmp / "bench")
    out = tmp / "run"
    run(RunConfig(bench=bench, out=out, method="tests.run.benchfix:FailOn", method_options={"word": "lamp"},
                  perception_factory=FACTORY, workers=0, render_size=SIZE), progress=False)
    return out


def test_csv_has_one_row_per_sample_with_boxes_costs_and_errors(run_dir, tmp_path):
    r = CliRunner().invoke(app, ["export", str(run_dir), "--out", str(tmp_path / "r.csv")])
    assert r.exit_code == 0, r.output
    rows = list(csv.DictReader((tmp_path / "r.csv").open()))
    assert len(rows) == 6 and len({row["sample_id"] for row in rows}) == 6
    for col in ("gt_cx", "gt_sz", "pred_cx", "iou", "acc25", "actions", "trans_s", "rot_s", "total_s",
                "error_kind", "error_where", "error", "name", "title"):
        assert col in rows[0], col
    failed = [row for row in rows if row["status"] == "failed"]
    assert len(failed) == 4 and all(row["error_kind"] == "RuntimeError" for row in failed)
    assert all("benchfix.py" in row["error_where"] for row in failed)
    assert all(row["actions"] == "1" for row in rows)  # the look before the failure is still paid
    assert float(rows[0]["gt_sx"]) > 0


def test_jsonl_and_failed_only(run_dir, tmp_path):
    r = CliRunner().invoke(app, ["export", str(run_dir), "-f", "jsonl", "--failed", "-o", str(tmp_path / "f.jsonl")])
    assert r.exit_code == 0, r.output
    rows = [json.loads(line) for line in (tmp_path / "f.jsonl").read_text().splitlines()]
    assert len(rows) == 4 and all(row["iou"] == 0.0 and row["acc25"] is False for row in rows)


def test_parquet(run_dir, tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    r = CliRunner().invoke(app, ["export", str(run_dir), "--format", "parquet"])
    assert r.exit_code == 0, r.output
    table = pq.read_table(run_dir / "results.parquet")
    assert table.num_rows == 6 and "gt_cx" in table.column_names
    assert table.column("status").to_pylist().count("failed") == 4


def test_parquet_without_pyarrow_says_how_to_install(run_dir, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # import pyarrow -> ImportError
    r = CliRunner().invoke(app, ["export", str(run_dir), "--format", "parquet", "-o", str(tmp_path / "x.parquet")])
    assert r.exit_code == 2 and "pip install -e .[parquet]" in r.stderr
    assert not (tmp_path / "x.parquet").exists()


def test_bad_format_and_several_runs_without_out(run_dir):
    r = CliRunner().invoke(app, ["export", str(run_dir), "--format", "xlsx"])
    assert r.exit_code == 2 and "csv | jsonl | parquet" in r.stderr
    r = CliRunner().invoke(app, ["export", str(run_dir), str(run_dir)])
    assert r.exit_code == 2 and "--out is required" in r.stderr


@pytest.mark.parametrize("fmt", ["csv", "jsonl", "parquet"])
def test_out_in_a_folder_that_does_not_exist_yet(run_dir, tmp_path, fmt):
    if fmt == "parquet":
        pytest.importorskip("pyarrow")
    target = tmp_path / "exports" / "deep" / f"r.{fmt}"
    r = CliRunner().invoke(app, ["export", str(run_dir), "--format", fmt, "--out", str(target)])
    assert r.exit_code == 0, r.output
    assert target.is_file() and [p.name for p in target.parent.iterdir()] == [target.name]


def test_out_that_cannot_be_written_names_it_and_leaves_no_temp(run_dir, tmp_path):
    (tmp_path / "afile").write_text("mine")
    target = tmp_path / "afile" / "r.csv"  # a file where the folder should be
    r = CliRunner().invoke(app, ["export", str(run_dir), "--out", str(target)])
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.exit_code == 2 and len(lines) == 1, r.output
    assert f"--out {target}: cannot write" in lines[0] and ".tmp" not in lines[0]
    assert (tmp_path / "afile").read_text() == "mine"


@pytest.mark.parametrize("fmt", ["csv", "jsonl", "parquet"])
def test_another_writers_temp_file_is_left_alone(run_dir, tmp_path, fmt):
    """Two exports to one file at once: each writes its own temp file (a fixed ``r.csv.tmp``
    was truncated by the second and renamed away under the first)."""
    if fmt == "parquet":
        pytest.importorskip("pyarrow")
    target = tmp_path / f"r.{fmt}"
    other = tmp_path / f"r.{fmt}.tmp"
    other.write_text("the other export, half written")
    r = CliRunner().invoke(app, ["export", str(run_dir), "--format", fmt, "--out", str(target)])
    assert r.exit_code == 0, r.output
    assert other.read_text() == "the other export, half written"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([target.name, other.name])


@pytest.mark.parametrize("fmt", ["csv", "jsonl"])
def test_out_dash_writes_to_stdout(run_dir, tmp_path, monkeypatch, fmt):
    """``--out -`` is stdout (the Unix convention), not a file named ``-``; the status line goes to stderr."""
    monkeypatch.chdir(tmp_path)
    r = CliRunner().invoke(app, ["export", str(run_dir), "--format", fmt, "--out", "-"])
    assert r.exit_code == 0, r.output
    assert not (tmp_path / "-").exists() and list(tmp_path.iterdir()) == []
    assert r.stderr == "6 rows -> stdout\n"
    f = CliRunner().invoke(app, ["export", str(run_dir), "--format", fmt, "--out", str(tmp_path / f"r.{fmt}")])
    assert f.exit_code == 0, f.output
    assert r.stdout_bytes == (tmp_path / f"r.{fmt}").read_bytes()  # the same bytes as the file
    rows = list(csv.DictReader(io.StringIO(r.stdout))) if fmt == "csv" else \
        [json.loads(line) for line in r.stdout.splitlines()]
    assert len(rows) == 6
    q = CliRunner().invoke(app, ["export", str(run_dir), "--format", fmt, "-o", "-", "--quiet", "--failed"])
    assert q.exit_code == 0 and q.stderr == "" and q.stdout.count("\n") == 4 + (fmt == "csv")


def test_out_dash_for_parquet_is_an_error(run_dir, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = CliRunner().invoke(app, ["export", str(run_dir), "--format", "parquet", "--out", "-"])
    assert r.exit_code == 2 and r.stdout == "", r.output
    assert r.stderr.startswith("error: --out -: stdout cannot take parquet") and r.stderr.count("\n") == 1
    assert list(tmp_path.iterdir()) == []


FORMULAS = ["=HYPERLINK(\"http://x\")", "+cmd|' /C calc'!A0", "-2+3", "@SUM(A1:A2)", "\tx", "'=already quoted"]


def test_csv_cells_that_start_a_formula_are_quoted_but_numbers_are_not(tmp_path):
    """OWASP CSV injection: a leading single quote makes a spreadsheet show the text, not run it."""
    from cgb.report.export import write

    rows = [{"sample_id": f, "name": "ok", "iou": -0.25, "note": "-0.5"} for f in FORMULAS]
    write(rows, tmp_path / "r.csv", "csv")
    got = list(csv.DictReader((tmp_path / "r.csv").open(newline="")))
    assert [g["sample_id"] for g in got] == ["'" + f for f in FORMULAS]
    assert {g["iou"] for g in got} == {"-0.25"} and {g["note"] for g in got} == {"-0.5"}
    write(rows, tmp_path / "r.jsonl", "jsonl")  # JSON Lines keep the values as they are
    assert [json.loads(line)["sample_id"] for line in (tmp_path / "r.jsonl").read_text().splitlines()] == FORMULAS


def test_report_table_csv_quotes_formula_cells():
    from cgb.report.tables import to_csv
    from cgb.report.types import Table

    text = to_csv(Table("t", "t", ["method", "Acc@0.25"], [["=1+1", -3.5], ["mcg", "12.0"]]))
    assert list(csv.reader(io.StringIO(text))) == [["method", "Acc@0.25"], ["'=1+1", "-3.5"], ["mcg", "12.0"]]


@pytest.mark.parametrize("name", ["results.sqlite", "config.json", "results.sqlite-wal", "results.sqlite-shm",
                                  "link"])
def test_export_refuses_the_runs_own_files_untouched(run_dir, name):
    import sqlite3

    own = run_dir / "results.sqlite"
    if name == "link":  # a symlink to the store is the store
        (run_dir / "link").unlink(missing_ok=True)
        (run_dir / "link").symlink_to(own)
    target = run_dir / name
    if name.endswith(("-wal", "-shm")):
        target.write_bytes(b"")  # SQLite's side files, as a live run has them
    before = target.read_bytes()
    r = CliRunner().invoke(app, ["export", str(run_dir), "-o", str(target)])
    assert r.exit_code == 2, r.output
    line = r.output.strip()
    assert "\n" not in line and "own" in line and str(target) in line, line
    assert target.read_bytes() == before
    db = sqlite3.connect(own)
    try:
        assert db.execute("SELECT COUNT(*) FROM results").fetchone()[0] == 6
    finally:
        db.close()  # before the next case: closing the last connection removes the -wal file
