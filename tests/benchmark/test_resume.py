"""Building into an existing benchmark: resume, refuse with the differences, or --overwrite (issues 15, 17)."""

from __future__ import annotations

import json
import math

import pytest
from tests.conftest import make_history
from typer.testing import CliRunner

from cgb.benchmark.build import MANIFEST, build_benchmark
from cgb.benchmark.resume import (
    BUILD_SETTINGS,
    BuildConflict,
    build_settings,
    check_out,
    describe,
    differences,
)
from cgb.geometry import Intrinsics, pose_from_yaw_pitch
from cgb.memory import writer as mem
from cgb.memory.reader import MemoryStore
from cgb.memory.writer import folder_conflicts, write_memory
from cgb.render.testing import box_room
from cgb.scenes.rscan.writer import write_root

SMALL = Intrinsics.scannet().scaled(64, 48)
OTHER = Intrinsics.scannet().scaled(80, 60)
ARGS = {"n_samples": 2, "seed": 1, "intrinsics": SMALL, "progress": False}


def _settings(**kw):
    base = {"schema_version": 1, "seed": 0, "category_version": "c1", "root": "../root",
            "config": {"n_samples": 250, "per_relation": None, "min_scenes_per_class": None, "workers": 4},
            "mode": "rendered", "intrinsics": SMALL}
    config = {**base.pop("config"), **kw.pop("config", {})}
    return build_settings(**{**base, **kw}, config=config)


@pytest.mark.parametrize("change,expected", [
    ({"seed": 5}, "--seed 0, not 5"),
    ({"intrinsics": OTHER}, "--memory-size 64x48, not 80x60"),
    ({"intrinsics": Intrinsics(64, 48, 50.0, 50.0, 31.5, 23.5)}, "memory camera intrinsics fx 57.758 fy 57.873 cx 31.441 cy 23.817, not fx 50 fy 50 cx 31.5 cy 23.5"),
    ({"mode": "real"}, "--memory rendered, not real"),
    ({"config": {"n_samples": 14}}, "--samples 250, not 14"),
    ({"config": {"per_relation": {"closest": 3}}}, '--per-relation default, not {"closest": 3}'),
    ({"config": {"min_scenes_per_class": 2}}, "--min-scenes default, not 2"),
    ({"config": {"queries": "sr3d.csv"}}, "--queries default, not sr3d.csv"),  # keys added later
    ({"category_version": "c2"}, "--categories c1, not c2"),
    ({"root": "../other"}, "scene root ../root, not ../other"),
])
def test_differences_name_the_setting(change, expected):
    diffs = differences(_settings(), _settings(**change))
    assert len(diffs) == 1 and describe(diffs) == expected


def test_how_a_build_runs_is_not_a_difference():
    assert differences(_settings(), _settings(config={"workers": 1})) == []


def test_check_out_refuses_files_and_foreign_folders(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(BuildConflict, match="exists and is not a folder"):
        check_out(tmp_path / "file", _settings())
    (tmp_path / "home").mkdir()
    (tmp_path / "home" / "notes.txt").write_text("mine")
    with pytest.raises(BuildConflict, match="not empty and holds no benchmark"):
        check_out(tmp_path / "home", _settings(), overwrite=True)
    (tmp_path / "empty").mkdir()
    assert check_out(tmp_path / "empty", _settings()) == []
    assert check_out(tmp_path / "new", _settings()) == []


def test_manifest_of_an_older_build_is_compared(tmp_path):
    """Roots built before build.json existed: the manifest's (resolved) settings."""
    manifest = {"schema_version": 1, "seed": 0, "category_version": "c1", "root": "../root",
                "config": {"n_samples": 250, "per_relation": None, "min_scenes_per_class": 4, "workers": 2},
                "memory": {"mode": "rendered", "intrinsics": OTHER.to_dict(), "width": 80, "height": 60}}
    (tmp_path / MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(BuildConflict, match=r"--memory-size 80x60, not 64x48\. Pass --overwrite"):
        check_out(tmp_path, _settings())
    assert check_out(tmp_path, _settings(intrinsics=OTHER)) == []  # the default min_scenes resolved to 4
    with pytest.raises(BuildConflict, match="--min-scenes 4, not 2"):
        check_out(tmp_path, _settings(intrinsics=OTHER, config={"min_scenes_per_class": 2}))
    (tmp_path / MANIFEST).write_text("{")
    with pytest.raises(BuildConflict, match="unreadable"):
        check_out(tmp_path, _settings())


def _poses(n: int = 3):
    return [pose_from_yaw_pitch((0.1 * i, -0.5, 1.4), math.radians(60 + 25 * i), -0.3) for i in range(n)]


def test_folder_conflicts_compare_camera_size_mode_and_pose(tmp_path):
    scan = box_room()
    write_memory(scan, tmp_path, _poses(), SMALL, progress=False)
    assert folder_conflicts(tmp_path, scan, _poses(), SMALL) == []
    assert folder_conflicts(tmp_path, scan, _poses(5), SMALL) == []  # more frames: a resume
    assert folder_conflicts(tmp_path / "none", scan, _poses(), SMALL) == []
    assert "camera 64x48" in folder_conflicts(tmp_path, scan, _poses(), OTHER)[0]
    moved = [p.translated_local((0, 0, -0.1)) for p in _poses()]
    assert folder_conflicts(tmp_path, scan, moved, SMALL) == ["frame 0 was taken at another pose"]
    index = json.loads((tmp_path / "index.json").read_text())
    (tmp_path / "index.json").write_text(json.dumps({**index, "mode": "real"}))
    assert folder_conflicts(tmp_path, scan, _poses(), SMALL) == ["mode real, not rendered"]


def test_frames_of_another_size_are_never_kept(tmp_path):
    """The old defect: intrinsics.txt rewritten for the new size while the frames stayed."""
    scan = box_room()
    write_memory(scan, tmp_path, _poses(), OTHER, progress=False)
    (tmp_path / "intrinsics.txt").write_text(json.dumps(SMALL.to_dict()))  # what the old code left
    (tmp_path / "index.json").unlink()
    assert folder_conflicts(tmp_path, scan, _poses(), SMALL) == ["frame 0 is 80x60, not 64x48"]
    write_memory(scan, tmp_path, _poses(), SMALL, progress=False)
    store = MemoryStore(tmp_path)
    assert all(f.rgb.shape == (48, 64, 3) for f in store)
    write_memory(scan, tmp_path, _poses(2), OTHER, progress=False)  # another camera: folder rewritten
    assert sorted(p.name for p in tmp_path.glob("frame-*.color.jpg")) == [
        "frame-000000.color.jpg", "frame-000001.color.jpg"]
    assert MemoryStore(tmp_path)[1].rgb.shape == (60, 80, 3)


@pytest.fixture(scope="module")
def room_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("room") / "root"
    write_root(root, [make_history()])
    return root


def _state(out):
    """(name -> (inode, mtime)) of every file: what a refused build must leave untouched."""
    return {str(p.relative_to(out)): (p.stat().st_ino, p.stat().st_mtime_ns) for p in sorted(out.rglob("*"))
            if p.is_file()}


@pytest.fixture(scope="module")
def small_build(room_root, tmp_path_factory):
    out = tmp_path_factory.mktemp("small") / "bench"
    build_benchmark(room_root, out, **ARGS)
    return out


def _copy(src, dst):
    import shutil

    shutil.copytree(src, dst)
    return dst


@pytest.mark.slow
@pytest.mark.parametrize("change,named", [
    ({"intrinsics": OTHER}, "--memory-size 64x48, not 80x60"),
    ({"seed": 2}, "--seed 1, not 2"),
    ({"n_samples": 3}, "--samples 2, not 3"),
])
def test_rebuild_with_other_settings_refuses_and_changes_nothing(room_root, small_build, tmp_path, change, named):
    out = _copy(small_build, tmp_path / "bench")
    before = _state(out)
    with pytest.raises(BuildConflict, match=named) as e:
        build_benchmark(room_root, out, **{**ARGS, **change})
    assert "--overwrite" in str(e.value)
    assert _state(out) == before


@pytest.mark.slow
def test_overwrite_rebuilds_like_a_fresh_build(room_root, small_build, tmp_path):
    out = _copy(small_build, tmp_path / "bench")
    (out / "memory" / "orphan").mkdir()
    (out / "memory" / "orphan" / "frame-000000.pose.txt").write_text("1 0 0 0\n")
    m = build_benchmark(room_root, out, **{**ARGS, "intrinsics": OTHER}, overwrite=True)
    fresh = build_benchmark(room_root, tmp_path / "fresh", **{**ARGS, "intrinsics": OTHER})
    assert m.memory == fresh.memory and m.counts == fresh.counts and m.config == fresh.config
    for name in ("descriptions.csv", "samples.jsonl", BUILD_SETTINGS):
        assert (out / name).read_bytes() == (tmp_path / "fresh" / name).read_bytes(), name
    assert sorted(p.name for p in (out / "memory").iterdir()) == sorted(m.memory["frames"])
    for sid in m.memory["frames"]:
        store = MemoryStore(out / "memory" / sid)
        assert store[0].rgb.shape == (60, 80, 3) and store.intrinsics == OTHER
        assert sorted(p.name for p in (out / "memory" / sid).iterdir()) == sorted(
            p.name for p in (tmp_path / "fresh" / "memory" / sid).iterdir())


@pytest.mark.slow
def test_overwrite_of_the_sample_count_keeps_valid_frames(room_root, small_build, tmp_path):
    out = _copy(small_build, tmp_path / "bench")
    frames = {k: v for k, v in _state(out).items() if "/frame-" in k}
    assert frames
    build_benchmark(room_root, out, **{**ARGS, "n_samples": 1}, overwrite=True)
    after = _state(out)
    assert all(after[k] == v for k, v in frames.items())  # not rendered again
    assert json.loads((out / MANIFEST).read_text())["config"]["n_samples"] == 1


@pytest.mark.slow
def test_interrupted_build_resumed_with_another_size_refuses(room_root, tmp_path, monkeypatch):
    from cgb.render import Renderer

    real = Renderer.render
    calls = {"n": 0}

    def crash(self, *a, **kw):
        calls["n"] += 1
        if calls["n"] > 10:
            raise KeyboardInterrupt("killed")
        return real(self, *a, **kw)

    monkeypatch.setattr(Renderer, "render", crash)
    out = tmp_path / "bench"
    with pytest.raises(KeyboardInterrupt):
        build_benchmark(room_root, out, **ARGS)
    monkeypatch.undo()
    assert not (out / MANIFEST).exists() and (out / BUILD_SETTINGS).is_file()
    with pytest.raises(BuildConflict, match="--memory-size 64x48, not 80x60"):
        build_benchmark(room_root, out, **{**ARGS, "intrinsics": OTHER})
    m = build_benchmark(room_root, out, **ARGS)  # the same settings resume
    assert all(MemoryStore(out / "memory" / s)[0].rgb.shape == (48, 64, 3) for s in m.memory["frames"])


@pytest.mark.slow
def test_memory_folder_of_another_camera_refuses_then_overwrites(room_root, small_build, tmp_path, monkeypatch):
    """A folder whose frames do not match although the settings do (older builds, edits)."""
    out = _copy(small_build, tmp_path / "bench")
    sid = sorted(json.loads((out / MANIFEST).read_text())["memory"]["frames"])[0]
    folder = out / "memory" / sid
    write_memory(box_room(), folder, _poses(2), OTHER, progress=False)  # foreign frames 0, 1
    with pytest.raises(BuildConflict, match=rf"memory/{sid} holds other frames \(camera 80x60"):
        build_benchmark(room_root, out, **ARGS)
    calls = []
    real = mem.save_frame
    monkeypatch.setattr(mem, "save_frame", lambda f, frame, fid: (calls.append(fid), real(f, frame, fid)))
    m = build_benchmark(room_root, out, **ARGS, overwrite=True)
    assert len(calls) == m.memory["frames"][sid]  # that folder only, completely
    assert MemoryStore(folder).intrinsics == SMALL


@pytest.mark.slow
def test_cli_refuses_in_one_line_and_overwrites(room_root, small_build, tmp_path):
    from cgb.cli import app

    out = _copy(small_build, tmp_path / "bench")
    args = ["build", str(room_root), "--out", str(out), "--samples", "2", "--seed", "1", "--quiet"]
    r = CliRunner().invoke(app, [*args, "--memory-size", "80x60"])
    assert r.exit_code == 2, r.output
    assert r.stderr.count("\n") == 1 and "--memory-size 64x48, not 80x60" in r.stderr and "--overwrite" in r.stderr
    r = CliRunner().invoke(app, [*args, "--memory-size", "80x60", "--overwrite", "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["memory"]["width"] == 80


def test_root_without_rescans_is_an_error(tmp_path):
    from cgb.cli import app

    write_root(tmp_path / "root", [make_history()])
    index = json.loads((tmp_path / "root" / "3RScan.json").read_text())
    index[0]["scans"] = []
    (tmp_path / "root" / "3RScan.json").write_text(json.dumps(index))
    with pytest.raises(ValueError, match="no scene has a readable rescan"):
        build_benchmark(tmp_path / "root", tmp_path / "out", **ARGS)
    r = CliRunner().invoke(app, ["build", str(tmp_path / "root"), "--out", str(tmp_path / "out"), "-q"])
    assert r.exit_code == 2 and r.stderr.count("\n") == 1 and "readable rescan" in r.stderr, r.output


def test_root_whose_rescans_all_fail_names_the_first_problem(tmp_path):
    write_root(tmp_path / "root", [make_history()])
    (tmp_path / "root" / "scene0_re1" / "semseg.v2.json").write_text("{")
    with pytest.raises(ValueError, match=r"no scene has a readable rescan.*1 scan\(s\) could not be read, "
                                         r"first: .*semseg.v2.json"):
        build_benchmark(tmp_path / "root", tmp_path / "out", **ARGS)


def test_build_files_follow_the_umask(room_root, tmp_path):
    """Every file and folder of a build is as open as the umask allows (not 0600 temp files)."""
    import os
    import stat

    old = os.umask(0o002)
    try:
        build_benchmark(room_root, tmp_path / "bench", **ARGS)
    finally:
        os.umask(old)
    modes = {str(p.relative_to(tmp_path)): stat.S_IMODE(p.stat().st_mode) for p in (tmp_path / "bench").rglob("*")}
    assert len(modes) > 20
    wrong = {k: oct(m) for k, m in modes.items() if m != (0o775 if (tmp_path / k).is_dir() else 0o664)}
    assert wrong == {}
