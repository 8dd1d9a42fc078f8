from __future__ import annotations

import json
import time

import pytest
from typer.testing import CliRunner

from cgb.benchmark.build import MANIFEST, Manifest, build_benchmark, parse_per_relation, parse_size
from cgb.benchmark.descriptions import read_descriptions_csv
from cgb.benchmark.samples import read_samples
from cgb.geometry import Intrinsics
from cgb.memory.reader import MemoryStore
from cgb.scenes.synthetic.generator import generate_root

SMALL = Intrinsics.scannet().scaled(160, 120)
ARGS = {"n_samples": 14, "seed": 5, "intrinsics": SMALL, "progress": False}


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    r = tmp_path_factory.mktemp("synth") / "root"
    generate_root(r, 2, seed=0)
    return r


@pytest.fixture(scope="module")
def built(root, tmp_path_factory):
    """One uninterrupted build of the 2-scene root: (out, manifest, seconds)."""
    out = tmp_path_factory.mktemp("built") / "bench"
    t0 = time.perf_counter()
    m = build_benchmark(root, out, **ARGS)
    return out, m, time.perf_counter() - t0


def _frame_files(d):
    return {str(p.relative_to(d)): (p.stat().st_ino, p.stat().st_mtime_ns) for p in sorted(d.rglob("frame-*"))}


def test_parse_size_and_quota():
    assert parse_size("648x484") == (648, 484)
    with pytest.raises(ValueError):
        parse_size("big")
    assert parse_per_relation("12") == 12
    assert parse_per_relation("closest=10, between=5") == {"closest": 10, "between": 5}
    with pytest.raises(ValueError, match="relations"):
        parse_per_relation("left_of=3")


@pytest.mark.slow
def test_build_synthetic_root(root, built):
    out, m, took = built
    descs = read_descriptions_csv(out / "descriptions.csv")
    samples = read_samples(out / "samples.jsonl")
    assert m.counts["descriptions"] == len(descs) > 0 and m.counts["samples"] == len(samples) == 14
    assert {d.relation for d in descs} >= {"closest", "farthest", "between", "supported_by"}
    mix = m.counts["sample_mix"]
    assert set(mix["instance"]) == {"unique", "multiple"}, mix
    assert set(mix["target"]) == {"static", "changed"}, mix
    # memory of every S_p and of every S_c's own sequence, readable by the store
    needed = {s.previous_scan for s in samples} | {s.current_scan for s in samples}
    assert set(m.memory["frames"]) == needed
    for sid in needed:
        store = MemoryStore(out / "memory" / sid)
        assert len(store) == m.memory["frames"][sid] > 0
        assert store[0].rgb.shape == (120, 160, 3)
    on_disk = Manifest.read(out / MANIFEST)
    assert on_disk.counts == m.counts and (out / on_disk.root).resolve() == root.resolve()
    assert m.memory["width"] == 160 and m.schema_version == 1
    assert not m.problems["memory_failed"] and not m.problems["unknown_labels"]
    assert took < 60, took


@pytest.mark.slow
def test_resume_after_interrupt_is_deterministic(root, built, tmp_path, monkeypatch):
    from cgb.render import Renderer

    out = tmp_path / "bench"
    calls = {"n": 0}
    real_render = Renderer.render

    def flaky(self, *a, **kw):
        calls["n"] += 1
        if calls["n"] > 40:
            raise KeyboardInterrupt("injected crash")  # a kill: not a per-scan failure
        return real_render(self, *a, **kw)

    monkeypatch.setattr(Renderer, "render", flaky)
    with pytest.raises(KeyboardInterrupt):
        build_benchmark(root, out, **ARGS)
    assert not (out / MANIFEST).exists()
    before = _frame_files(out / "memory")
    assert 0 < len(before) // 4 <= 40
    renders = {"n": 0}

    def counting(self, *a, **kw):
        renders["n"] += 1
        return real_render(self, *a, **kw)

    monkeypatch.setattr(Renderer, "render", counting)
    m = build_benchmark(root, out, **ARGS)
    after = _frame_files(out / "memory")
    assert all(after[k] == v for k, v in before.items())  # finished frames were not rewritten
    total = m.counts["memory_frames"]
    assert renders["n"] == total - len(before) // 4
    assert len(after) == 4 * total
    samples = read_samples(out / "samples.jsonl")
    assert len({s.sample_id for s in samples}) == len(samples) == 14
    descs = read_descriptions_csv(out / "descriptions.csv")
    assert len({d.key for d in descs}) == len(descs)
    # the resumed build equals the uninterrupted one with the same seed
    ref_out, ref, _ = built
    for name in ("descriptions.csv", "samples.jsonl"):
        assert (out / name).read_bytes() == (ref_out / name).read_bytes(), name
    assert m.memory["frames"] == ref.memory["frames"]
    for sid in m.memory["frames"]:
        a, b = MemoryStore(out / "memory" / sid), MemoryStore(ref_out / "memory" / sid)
        assert [p.matrix.tolist() for p in a.poses] == [p.matrix.tolist() for p in b.poses]


@pytest.mark.slow
def test_scan_whose_memory_fails_is_replaced(root, built, tmp_path, monkeypatch):
    import cgb.benchmark.build as memory

    broken = next(k for k, v in built[1].memory["roles"].items() if v == ["previous"])
    real = memory.trajectory_for

    def failing(scan, seed=0):
        if scan.id == broken:
            raise ValueError("no free floor space (injected)")
        return real(scan, seed)

    monkeypatch.setattr(memory, "trajectory_for", failing)
    tiny = Intrinsics(64, 48, 58.0, 58.0, 31.5, 23.5)
    m = build_benchmark(root, tmp_path / "b", **{**ARGS, "n_samples": 6, "intrinsics": tiny})
    assert list(m.problems["memory_failed"]) == [broken]
    assert "injected" in m.problems["memory_failed"][broken]
    samples = read_samples(tmp_path / "b" / "samples.jsonl")
    assert samples and all(broken not in (s.previous_scan, s.current_scan) for s in samples)
    assert set(m.memory["frames"]) == {s.previous_scan for s in samples} | {s.current_scan for s in samples}


@pytest.mark.slow
def test_cli_build_and_stats(root, tmp_path):
    from cgb.cli import app

    out = tmp_path / "bench"
    r = CliRunner().invoke(app, ["build", str(root), "--out", str(out), "--samples", "7", "--memory-size", "64x48", "-j", "2",
                                 "--quiet", "--json"])
    assert r.exit_code == 0, r.output
    m = json.loads(r.output)
    assert m["counts"]["samples"] == 7 and m["memory"]["height"] == 48
    r = CliRunner().invoke(app, ["stats", str(out)])
    assert r.exit_code == 0 and (out / "word_frequency.png").is_file()
    r = CliRunner().invoke(app, ["build", str(root), "--out", str(out), "--memory", "paper"])
    assert r.exit_code != 0 and "--memory" in r.output
    r = CliRunner().invoke(app, ["build", str(root), "--out", str(tmp_path / "real"), "--memory", "real"])
    assert r.exit_code != 0 and "sequence" in r.output
    r = CliRunner().invoke(app, ["build", str(tmp_path / "missing"), "--out", str(out)])
    assert r.exit_code != 0


def test_problems_are_reported_not_fatal(tmp_path):
    from tests.benchmark.bench_layouts import living_room, make_scan, obj, scene_of

    from cgb.scenes.categories import clear_unknown_labels

    clear_unknown_labels()
    room = living_room("r")
    room.objects[20] = obj(20, "flux capacitor", [3, 3, 0], [3.2, 3.2, 0.3])
    empty = make_scan("e", "e", [obj(1, "wall", [0, 0, 0], [1, 0.1, 2])])
    m = build_benchmark(tmp_path / "root", tmp_path / "out", scenes=[scene_of(room), scene_of(empty)],
                        n_samples=0, min_scenes_per_class=1, progress=False)
    assert m.problems["scans_without_descriptions"] == ["e"]
    assert m.problems["scans_without_objects"] == ["e"]
    assert m.problems["unknown_labels"] == {"flux capacitor": 1}
    descs = read_descriptions_csv(tmp_path / "out" / "descriptions.csv")
    assert descs and all("unknown" not in (d.target_label, *d.anchor_labels) for d in descs)
    assert m.counts["samples"] == 0 and m.counts["memory_frames"] == 0


def test_lean_scenes_keep_objects_and_reload_meshes(root):
    from cgb.benchmark.scene_loading import full_scan, is_lean, load_scenes
    from cgb.scenes import load_root

    lean, problems = load_scenes(root, progress=False)
    full = load_root(root)
    assert not problems and [s.id for s in lean] == [s.id for s in full]
    a, b = lean[0].rescans[0], full[0].rescans[0]
    assert is_lean(a) and not is_lean(b) and len(a.mesh.faces) == 1
    assert sorted(a.objects) == sorted(b.objects)
    assert all(a.objects[i].box.to_list() == b.objects[i].box.to_list() for i in a.objects)
    again = full_scan(root, a)
    assert not is_lean(again) and len(again.mesh.faces) == len(b.mesh.faces)
    assert abs(again.mesh.vertices - b.mesh.vertices).max() < 1e-5


def test_build_with_another_category_table(tmp_path):
    from tests.benchmark.bench_layouts import living_room, scene_of

    table = tmp_path / "mine.tsv"
    table.write_text("Label\tcategory\nchair\tseat\nsofa\tseat\ntable\ttable\nlamp\tlight\nwall\twall\n"
                     "cabinet\tcabinet\n", encoding="utf-8")
    m = build_benchmark(tmp_path / "root", tmp_path / "out", scenes=[scene_of(living_room("r"))],
                        n_samples=0, min_scenes_per_class=1, progress=False, categories=table)
    assert m.category_version.startswith("table sha256:")
    assert (tmp_path / "out" / "categories.tsv").read_bytes() == table.read_bytes()
    assert m.problems["unknown_labels"] == {"plant": 2}  # not in this table
    descs = read_descriptions_csv(tmp_path / "out" / "descriptions.csv")
    labels = {d.target_label for d in descs} | {a for d in descs for a in d.anchor_labels}
    assert labels and labels <= {"seat", "table", "light", "cabinet"}
    assert "seat" in labels  # chairs and the sofa merged
    bad = tmp_path / "bad.tsv"
    bad.write_text("label,category\n", encoding="utf-8")
    with pytest.raises(ValueError, match="bad.tsv.*missing column"):
        build_benchmark(tmp_path / "root", tmp_path / "out2", scenes=[scene_of(living_room("r"))],
                        n_samples=0, progress=False, categories=bad)
