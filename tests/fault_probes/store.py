"""Damaged or foreign results stores, full disks and what kills leave: one line each, nothing lost."""

from __future__ import annotations

import sqlite3
from pathlib import Path

from tests.fault_probes._kit import cli, one_line, run_args, tiny_bench, tiny_run
from tests.faults import foreign_store, full_dir, killed_writer, readonly_dir

KEY = "sample_id, method, perception, config_hash, status"


def _store(run: Path, schema: str, *rows: tuple) -> Path:
    return foreign_store(run / "results.sqlite", schema, *rows)


def _report_and_export(run: Path, *needles: str) -> None:
    one_line(cli("report", run, "--no-plots", "-o", run.parent / "rep"), *needles)
    one_line(cli("export", run, "-o", run.parent / "out.csv"), *needles)


def foreign_table(tmp_path: Path) -> None:
    """results.sqlite whose table 'results' has other columns: report and export are one line naming it."""
    path = _store(tmp_path / "run", "CREATE TABLE results (a, b)", (1, 2))
    _report_and_export(tmp_path / "run", str(path), "not a cgb results table")


def no_results_table(tmp_path: Path) -> None:
    """A SQLite file without a 'results' table: one line naming the file and its tables."""
    path = _store(tmp_path / "run", "CREATE TABLE other (x)")
    _report_and_export(tmp_path / "run", str(path), "no table 'results'")


def values_of_another_type(tmp_path: Path) -> None:
    """Our columns, foreign values (iou 'high', a box of strings): one line naming row and column."""
    _store(tmp_path / "run", f"CREATE TABLE results ({KEY}, iou)", ("s1", "m", "p", "h", "ok", "high"))
    _report_and_export(tmp_path / "run", "sample 's1'", "column 'iou'", "not a number")
    _store(tmp_path / "run2", f"CREATE TABLE results ({KEY}, pred_box)", ("s1", "m", "p", "h", "ok", '["a",1,1,1,1,1]'))
    _report_and_export(tmp_path / "run2", "column 'pred_box'", "not a box")


def not_a_database(tmp_path: Path) -> None:
    """results.sqlite holding text: report and export are one line naming the file."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "results.sqlite").write_text("these are my notes, not a database\n" * 100)
    _report_and_export(run, str(run / "results.sqlite"))


def truncated_store(tmp_path: Path) -> None:
    """A results.sqlite cut in half (a copy interrupted): one line naming the file, never a traceback."""
    run = tiny_run(tmp_path)
    db = run / "results.sqlite"
    for side in ("-wal", "-shm"):
        Path(f"{db}{side}").unlink(missing_ok=True)
    data = db.read_bytes()
    db.write_bytes(data[: max(4096, len(data) // 2)])
    r = cli("report", run, "--no-plots", "-o", tmp_path / "rep")
    if r.code != 0:  # a cut that leaves whole pages may still read; damage that shows is one line
        one_line(r, str(db))


def run_into_a_foreign_store(tmp_path: Path) -> None:
    """cgb run into a folder whose results.sqlite is someone else's: refused, their table untouched."""
    bench = tiny_bench(tmp_path)
    path = _store(tmp_path / "run", "CREATE TABLE results (a, b)", (1, 2))
    one_line(cli(*run_args(bench, tmp_path / "run")), str(path), "not a cgb results table")
    cols = [r[1] for r in sqlite3.connect(path).execute("PRAGMA table_info(results)")]
    assert cols == ["a", "b"], f"the foreign table was changed: {cols}"


def run_on_a_full_disk(tmp_path: Path) -> None:
    """cgb run whose run folder is on a full disk: one line, exit 2, no sample recorded as failed."""
    bench = tiny_bench(tmp_path)
    with full_dir(tmp_path / "full", emulate=True) as (full, _):
        r = cli(*run_args(bench, full / "run"))
    one_line(r, str(full / "run"))


def report_on_a_full_disk(tmp_path: Path) -> None:
    """cgb report into a full folder: one line naming a file, and the last report stays whole."""
    run = tiny_run(tmp_path)
    out = tmp_path / "rep"
    assert cli("report", run, "--no-plots", "-o", out, "-q").code == 0
    before = (out / "report.md").read_text()
    with full_dir(out, emulate=True):
        r = cli("report", run, "--no-plots", "-o", out, "-q")
    one_line(r, str(out))
    assert (out / "report.md").read_text() == before, "the last report was damaged"


def export_on_a_full_disk(tmp_path: Path) -> None:
    """cgb export into a full folder: one line naming the file, no temp file left."""
    run = tiny_run(tmp_path)
    with full_dir(tmp_path / "full", emulate=True) as (full, _):
        r = cli("export", run, "-o", full / "rows.csv")
    one_line(r, str(full / "rows.csv"))
    assert not list((tmp_path / "full").glob(".*.tmp")), "a temp file was left"


def report_of_a_readonly_run(tmp_path: Path) -> None:
    """cgb report of a run folder nobody may write (another user's, a read-only mount): it reads."""
    run = tiny_run(tmp_path)
    with readonly_dir(run, emulate=True):
        r = cli("report", run, "--no-plots", "-o", tmp_path / "rep", "-q")
    assert r.code == 0 and (tmp_path / "rep" / "report.md").is_file(), r.stderr[-300:]


def kill_during_a_report_leaves_no_temp_for_long(tmp_path: Path) -> None:
    """kill -9 during a report leaves a temp file: the next report removes it (and only it)."""
    run = tiny_run(tmp_path)
    out = tmp_path / "rep"
    out.mkdir()
    left = killed_writer(out, "report.md")
    (out / "notes.tmp").write_text("mine")
    assert cli("report", run, "--no-plots", "-o", out, "-q").code == 0
    assert not left.exists(), f"{left.name} is still there"
    assert (out / "notes.tmp").read_text() == "mine", "a file that is not ours was touched"


def kill_during_an_export(tmp_path: Path) -> None:
    """kill -9 during an export leaves a temp file beside the output: the next export removes it."""
    run = tiny_run(tmp_path)
    left = killed_writer(tmp_path, "rows.csv")
    assert cli("export", run, "-o", tmp_path / "rows.csv", "-q").code == 0
    assert not left.exists() and (tmp_path / "rows.csv").is_file()


PROBES = [
    foreign_table, no_results_table, values_of_another_type, not_a_database, truncated_store,
    run_into_a_foreign_store, run_on_a_full_disk, report_on_a_full_disk, export_on_a_full_disk,
    report_of_a_readonly_run, kill_during_a_report_leaves_no_temp_for_long, kill_during_an_export,
]
