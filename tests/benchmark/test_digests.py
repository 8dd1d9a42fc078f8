"""Digests of every file of a build, the benchmark identity over them, and ``cgb verify``."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from tests.benchmark.small_build import built_bench
from typer.testing import CliRunner

from cgb.benchmark.digests import DIGESTS, BenchmarkDamaged, defining_files, identity, verify
from cgb.cli import app
from cgb.run.provenance import bench_hash, bench_identity


@pytest.fixture
def bench(tmp_path) -> Path:
    return built_bench(tmp_path)


def _scan_dir(bench: Path) -> Path:
    return sorted((bench / "memory").iterdir())[0]


def _garble_same_size(path: Path, start: int = 200, n: int = 64) -> None:
    b = bytearray(path.read_bytes())
    for i in range(start, min(start + n, len(b))):
        b[i] ^= 0x5A
    path.write_bytes(bytes(b))


def test_build_records_every_defining_file(bench):
    d = json.loads((bench / DIGESTS).read_text())
    listed = set(d["files"])
    on_disk = {p.relative_to(bench).as_posix() for p in bench.rglob("*") if p.is_file()}
    assert listed == on_disk - {"manifest.json", DIGESTS}
    kinds = {Path(n).name.split(".", 1)[-1] if "frame-" in n else Path(n).name for n in listed}
    assert {"color.jpg", "depth.png", "instance.png", "pose.txt", "index.json", "intrinsics.txt",
            "thumbs.color.npy", "thumbs.depth.npy", "thumbs.instance.npy", "thumbs.json",
            "descriptions.csv", "samples.jsonl", "samples.csv", "build.json"} <= kinds
    m = json.loads((bench / "manifest.json").read_text())
    assert m["digests"]["files"] == len(listed) and m["digests"]["file"] == DIGESTS
    assert m["digests"]["bytes"] == sum(v[0] for v in d["files"].values())


def test_identity_covers_memory_frames_and_is_checked_cheaply(bench, tmp_path):
    ident = bench_identity(bench)
    assert ident.covers == "digests" and len(ident.hash) == 12 and ident.files > 800
    # A copy of the same build has the same identity; a memory file of another size is refused.
    twin = tmp_path / "twin"
    shutil.copytree(bench, twin)
    assert bench_hash(twin) == ident.hash
    frame = next(_scan_dir(twin).glob("frame-*.color.jpg"))
    frame.write_bytes(frame.read_bytes() + b"\0")
    with pytest.raises(BenchmarkDamaged, match=frame.name):
        bench_hash(twin)
    # Same-size edits of the top-level files are re-hashed (a target box moved in samples.jsonl).
    samples = bench / "samples.jsonl"
    text = samples.read_text()
    i = text.index('"gt_box": [') + len('"gt_box": [')
    digit = next(k for k in range(i, len(text)) if text[k].isdigit())
    samples.write_text(text[:digit] + str((int(text[digit]) + 1) % 10) + text[digit + 1:])
    with pytest.raises(BenchmarkDamaged, match="samples.jsonl"):
        bench_hash(bench)


def test_a_benchmark_without_digests_gets_the_older_identity_and_says_so(bench):
    m = json.loads((bench / "manifest.json").read_text())
    del m["digests"]
    (bench / "manifest.json").write_text(json.dumps(m))
    (bench / DIGESTS).unlink()
    ident = identity(bench)
    assert ident.covers == "legacy" and len(ident.hash) == 12 and "before" in ident.note


def test_identity_is_the_same_for_a_rebuild(bench, tmp_path):
    """A build is deterministic, so rebuilding the same settings gives the same identity."""
    from cgb.benchmark.build import build_benchmark
    from cgb.geometry import Intrinsics

    # build.json records the root relative to the benchmark: the same layout, elsewhere.
    shutil.copytree((bench.parent / "root").resolve(), tmp_path / "again" / "root")
    again = tmp_path / "again" / "bench"
    build_benchmark(tmp_path / "again" / "root", again, n_samples=4, seed=5,
                    intrinsics=Intrinsics.scannet().scaled(64, 48), progress=False)
    assert (again / DIGESTS).read_bytes() == (bench / DIGESTS).read_bytes()
    assert bench_hash(again) == bench_hash(bench)


def _verify(bench: Path, *extra: str):
    return CliRunner().invoke(app, ["verify", str(bench), *extra])


def test_verify_an_intact_benchmark(bench):
    r = _verify(bench)
    assert r.exit_code == 0, r.output
    assert "intact" in r.stdout and r.stderr == ""


def test_verify_catches_a_same_size_garbled_thumbnail_stack(bench):
    """The sizes match, so only re-hashing finds it; reading it gives wrong previews, not an error."""
    stack = _scan_dir(bench) / "thumbs.color.npy"
    _garble_same_size(stack, start=stack.stat().st_size // 2)
    assert np.load(stack).shape[0] > 0  # still a valid array: nothing else would notice
    r = _verify(bench)
    assert r.exit_code == 1, r.output
    lines = r.stdout.splitlines()
    assert lines == [f"changed {stack.relative_to(bench).as_posix()}: same size ({stack.stat().st_size} bytes), "
                     + lines[0].split("), ", 1)[1]], lines
    assert "1 damaged" in r.stderr


def test_verify_lists_each_changed_missing_and_extra_file_on_one_line(bench):
    scan = _scan_dir(bench)
    frames = sorted(scan.glob("frame-*.depth.png"))
    frames[0].unlink()
    _garble_same_size(scan / "index.json", start=5, n=1)
    (scan / "frame-999999.color.jpg").write_bytes(b"stray")
    (bench / "descriptions.csv").write_text("truncated")
    r = _verify(bench, "--json")
    assert r.exit_code == 1
    got = json.loads(r.stdout)
    rel = scan.relative_to(bench).as_posix()
    assert got["missing"] == [f"{rel}/{frames[0].name}"]
    assert sorted(got["changed"]) == ["descriptions.csv", f"{rel}/index.json"]
    assert got["extra"] == [f"{rel}/frame-999999.color.jpg"]
    plain = _verify(bench).stdout.splitlines()
    assert len(plain) == 4 and [ln.split()[0] for ln in plain].count("changed") == 2


def test_verify_a_changed_or_missing_digests_file(bench):
    (bench / DIGESTS).write_text((bench / DIGESTS).read_text().replace('"format": 1', '"format":  1'))
    r = _verify(bench)
    assert r.exit_code == 1 and "digests.json: changed since the build" in r.stdout
    (bench / DIGESTS).unlink()
    r = _verify(bench)
    assert r.exit_code == 1 and "digests.json: missing" in r.stdout


@pytest.mark.parametrize("case", ["no folder", "no manifest", "no digests", "bad manifest"])
def test_verify_without_anything_to_check_against_is_one_line_exit_2(bench, tmp_path, case):
    target = bench
    if case == "no folder":
        target = tmp_path / "nothing"
    elif case == "no manifest":
        (bench / "manifest.json").unlink()
    elif case == "no digests":
        m = json.loads((bench / "manifest.json").read_text())
        del m["digests"]
        (bench / "manifest.json").write_text(json.dumps(m))
    else:
        (bench / "manifest.json").write_text('{"digests": [1]}')
    r = _verify(target)
    assert r.exit_code == 2, r.output
    lines = r.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in r.output
    if case == "no digests":
        assert "built before cgb recorded file digests" in lines[0]


def test_verify_is_parallel_and_agrees_with_one_thread(bench):
    _garble_same_size(next(_scan_dir(bench).glob("frame-*.instance.png")), start=40, n=4)
    one, many = verify(bench, workers=1), verify(bench, workers=8)
    assert one.lines == many.lines and len(one.lines) == 1 and one.files == many.files


def test_defining_files_skip_manifest_and_digests(bench):
    names = list(defining_files(bench))
    assert names == sorted(names) and "manifest.json" not in names and DIGESTS not in names


def test_provenance_records_what_the_hash_covers(bench, tmp_path):
    from types import SimpleNamespace

    from tests.run.benchfix import make_bench

    from cgb.run.provenance import LEGACY_COVERS, report_provenance, run_provenance
    from cgb.run.runner import DEFAULT_PERCEPTION_FACTORY

    cfg = SimpleNamespace(bench=bench, method="lookaround", method_options={}, perception=None,
                          perception_factory=DEFAULT_PERCEPTION_FACTORY)
    assert run_provenance(cfg)["bench_hash_covers"] == "digests"
    old = run_provenance(SimpleNamespace(**{**vars(cfg), "bench": make_bench(tmp_path / "old", memory_frames=0)}))
    assert old["bench_hash_covers"] == "legacy"
    lines = [report_provenance([SimpleNamespace(path=tmp_path, rows=[], config={**p, "bench": "b"})])[0]
             for p in (run_provenance(cfg), old)]
    assert LEGACY_COVERS not in lines[0] and LEGACY_COVERS in lines[1]
