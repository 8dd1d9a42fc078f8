"""Atomic writes: all or nothing, and files created with the user's umask (issue 17)."""

from __future__ import annotations

import os
import stat
import threading

import pytest

from cgb.scenes.errors import atomic_open, atomic_write
from tests.faults import killed_writer


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


@pytest.fixture
def umask():
    """Set the process umask for one test (restored after)."""
    old = os.umask(0o022)
    os.umask(old)

    def set_(mask: int) -> None:
        os.umask(mask)

    yield set_
    os.umask(old)


@pytest.mark.parametrize("mask", [0o022, 0o002, 0o077, 0o027])
def test_files_get_the_umask(tmp_path, umask, mask):
    umask(mask)
    atomic_write(tmp_path / "a.txt", "hello")
    with atomic_open(tmp_path / "b.csv", "w", encoding="utf-8", newline="") as f:
        f.write("x,y\n")
    assert _mode(tmp_path / "a.txt") == _mode(tmp_path / "b.csv") == 0o666 & ~mask


def test_failure_keeps_the_old_file_and_leaves_no_temp(tmp_path):
    path = tmp_path / "f.json"
    atomic_write(path, "old")
    with pytest.raises(RuntimeError), atomic_open(path, "w") as f:
        f.write("half written")
        raise RuntimeError("killed")
    assert path.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.json"]


def test_concurrent_writers_each_write_a_whole_file(tmp_path):
    path = tmp_path / "shared.bin"
    blobs = [bytes([i]) * 200_000 for i in range(8)]
    threads = [threading.Thread(target=atomic_write, args=(path, b)) for b in blobs]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert path.read_bytes() in blobs
    assert [p.name for p in tmp_path.iterdir()] == ["shared.bin"]


def test_mode_is_checked(tmp_path):
    with pytest.raises(ValueError, match="mode"), atomic_open(tmp_path / "x", "a"):
        pass


def test_synthetic_root_files_follow_the_umask(tmp_path, umask, history):
    """``write_root`` (what ``cgb synth`` writes) under a group-sharing umask."""
    from cgb.scenes.rscan.writer import write_root

    umask(0o002)
    write_root(tmp_path / "root", [history])
    files = [p for p in (tmp_path / "root").rglob("*") if p.is_file()]
    assert len(files) >= 8
    assert {p.name: _mode(p) for p in files if _mode(p) != 0o664} == {}


def test_a_file_where_the_folder_should_be_is_named_by_the_file_meant(tmp_path):
    (tmp_path / "afile").write_text("mine")
    for target in (tmp_path / "afile" / "x.json", tmp_path / "afile" / "sub" / "x.json"):
        with pytest.raises(NotADirectoryError) as e:
            atomic_write(target, "new")
        assert e.value.filename == str(target)
    assert (tmp_path / "afile").read_text() == "mine"


def test_a_killed_writers_temp_file_is_cleaned_and_nothing_else(tmp_path):
    from cgb.scenes.errors import STALE_AFTER_S, clean_stale_temps, temp_name

    left = killed_writer(tmp_path, "table1.md").name
    assert left.startswith(".table1.md.")
    mine = tmp_path / temp_name("summary.json")  # a live writer's (this process)
    mine.write_text("being written")
    old_style = tmp_path / ".report.md.0123abcd.tmp"  # an older version's name, no pid in it
    old_style.write_text("x")
    others = [tmp_path / "notes.tmp", tmp_path / ".notes.tmp", tmp_path / "table1.md"]
    for p in others:
        p.write_text("not ours")
    (tmp_path / ".sub.1-abcd-0123abcd.tmp").mkdir()  # a folder, even of our pattern: never touched
    assert [p.name for p in clean_stale_temps(tmp_path)] == [left]
    assert mine.exists() and old_style.exists() and all(p.exists() for p in others)
    # Past the age limit the older version's file goes too (its writer cannot be checked).
    later = clean_stale_temps(tmp_path, now=old_style.stat().st_mtime + STALE_AFTER_S + 1)
    assert old_style in later and not old_style.exists()


def test_the_next_report_cleans_what_a_killed_report_left(tmp_path):
    """kill -9 during a report leaves a temp file; the next ``write_report`` into the folder removes it."""
    from cgb.report.tables import write_report

    out = tmp_path / "report"
    out.mkdir()
    left = killed_writer(out, "table1.md").name
    write_report([], out, [], plots=False)
    assert not (out / left).exists() and (out / "report.md").is_file()
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]


def test_builds_runs_and_memory_writes_clean_their_folders_too(tmp_path):
    """The next build (its root and each memory folder it writes) and the next run (its folder) remove
    what a killed writer left there."""
    from cgb.benchmark.resume import start_build
    from cgb.env import default_start_pose
    from cgb.geometry import Intrinsics
    from cgb.memory.writer import write_memory
    from cgb.run.runner import RunConfig, write_config
    from tests.conftest import make_history
    from tests.run.benchfix import make_bench

    bench = make_bench(tmp_path / "bench", memory_frames=0)
    run_dir, mem = tmp_path / "run", tmp_path / "mem"
    for d in (run_dir, mem):
        d.mkdir()
    left = [killed_writer(bench, "build.json"), killed_writer(run_dir, "config.json"),
            killed_writer(mem, "index.json")]
    start_build(bench, {"seed": 0}, [])
    write_config(RunConfig(bench=bench, out=run_dir, method="lookaround"))
    pose = default_start_pose()
    write_memory(make_history().rescans[0], mem, [pose, pose.yawed(1.0)], Intrinsics.scannet().scaled(32, 24),
                 progress=False, workers=1)
    assert not [p for p in left if p.exists()]
