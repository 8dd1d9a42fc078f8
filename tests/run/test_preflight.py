"""Preflight of a benchmark: index.json against the frames on disk, manifest field types, empty samples."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cgb.cli import app
from cgb.run.preflight import PreflightError, check_benchmark
from cgb.run.runner import read_samples
from tests.run.benchfix import FACTORY, make_bench


@pytest.fixture(scope="module")
def pristine(tmp_path_factory) -> Path:
    return make_bench(tmp_path_factory.mktemp("bench"), memory_frames=6)


@pytest.fixture
def bench(pristine, tmp_path) -> Path:
    shutil.copytree(pristine, tmp_path / "bench")
    return tmp_path / "bench"


def _memory(bench: Path) -> Path:
    return next((bench / "memory").iterdir())


def _edit_json(path: Path, **fields) -> None:
    d = json.loads(path.read_text())
    d.update(fields)
    path.write_text(json.dumps(d))


def _check(bench: Path) -> None:
    check_benchmark(bench, read_samples(bench))


def test_the_pristine_benchmark_passes(bench):
    _check(bench)


def test_an_index_that_lists_fewer_frames_than_the_folder_holds(bench):
    index = _memory(bench) / "index.json"
    ids = json.loads(index.read_text())["frame_ids"]
    _edit_json(index, frame_ids=ids[:3], count=3)
    with pytest.raises(PreflightError) as e:
        _check(bench)
    assert str(e.value).startswith(f"{index}: field 'frame_ids' lists 3 frames, but the folder holds 6")


def test_an_index_that_lists_a_frame_that_does_not_exist(bench):
    mem = _memory(bench)
    (mem / "frame-000004.instance.png").unlink()
    with pytest.raises(PreflightError, match=r"index.json: field 'frame_ids' lists frame 4, but .*"
                                             r"frame-000004.instance.png does not exist"):
        _check(bench)


def test_an_index_that_disagrees_with_the_manifest_count(bench):
    mem = _memory(bench)
    _edit_json(bench / "manifest.json", memory={**json.loads((bench / "manifest.json").read_text())["memory"],
                                                "frames": {mem.name: 154}})
    with pytest.raises(PreflightError, match=rf"lists 6 frames, but .*manifest.json field 'memory.frames.{mem.name}' "
                                             r"says 154"):
        _check(bench)


def _run(bench: Path, out: Path):
    return CliRunner().invoke(app, ["run", str(bench), "-o", str(out), "-j", "0", "--size", "96x72", "--quiet",
                                    "-m", "lookaround", "--perception-factory", FACTORY])


def _one_line(r) -> str:
    assert r.exit_code == 2, r.output
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in r.output, r.output
    return lines[0]


@pytest.mark.parametrize("field,value,says", [
    ("root", 5, "field 'root' must be a string (the scene root's path), not a number"),
    ("root", ["root"], "field 'root' must be a string (the scene root's path), not a list"),
    ("memory", [1], "field 'memory' must be an object, not a list"),
    ("memory", {"width": "wide", "height": 72}, "field 'memory.width' must be a number, not a string"),
])
def test_manifest_fields_of_the_wrong_type_are_one_line(bench, tmp_path, field, value, says):
    _edit_json(bench / "manifest.json", **{field: value})
    line = _one_line(_run(bench, tmp_path / "out"))
    assert line == f"error: {bench / 'manifest.json'}: {says}"
    import cgb

    with pytest.raises(ValueError, match="manifest.json: field"):
        cgb.load_benchmark(bench)


def test_a_manifest_that_is_a_list(bench, tmp_path):
    (bench / "manifest.json").write_text("[]")
    assert "manifest.json: must be a JSON object" in _one_line(_run(bench, tmp_path / "out"))


def test_an_empty_samples_file_is_one_line(bench, tmp_path):
    (bench / "samples.jsonl").write_text("\n")
    line = _one_line(_run(bench, tmp_path / "out"))
    assert line == f"error: {bench / 'samples.jsonl'}: no samples (the file is empty)"
    assert not (tmp_path / "out" / "results.sqlite").exists()


def test_cli_run_stops_at_a_damaged_index(bench, tmp_path):
    index = _memory(bench) / "index.json"
    _edit_json(index, frame_ids=[0, 1, 2], count=3)
    assert str(index) in _one_line(_run(bench, tmp_path / "out"))
