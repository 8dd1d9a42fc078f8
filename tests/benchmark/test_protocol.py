"""Sampling protocols: cgb's default and the paper's reading, on a 3RScan-layout root with splits."""

from __future__ import annotations

import json
from collections import Counter

import pytest

from cgb.benchmark.descriptions import class_sets, scan_descriptions
from cgb.benchmark.protocol import COARSE_TYPES, SamplingProtocol, preset
from cgb.benchmark.record import COARSE_TYPE
from cgb.benchmark.samples import select_samples
from cgb.scenes import load_root
from cgb.scenes.rscan.writer import write_root
from cgb.scenes.synthetic.generator import generate_scenes

SPLITS = ["validation", "validation", "train", "test", "validation"]


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    path = tmp_path_factory.mktemp("root")
    scenes = generate_scenes(len(SPLITS), 7, n_rescans=3, realism="clean")
    write_root(path, scenes, splits={sc.id: s for sc, s in zip(scenes, SPLITS, strict=True)})
    loaded = load_root(path)
    classes = class_sets(loaded, 2)
    descs = [d for sc in loaded for scan in sc.scans for d in scan_descriptions(sc, scan, classes, seed=0)]
    return path, loaded, descs


def test_the_reader_keeps_each_scenes_split(root):
    path, scenes, _ = root
    assert [sc.split for sc in scenes] == SPLITS
    assert [e["type"] for e in json.loads((path / "3RScan.json").read_text())] == SPLITS


def test_cgb_draws_from_every_scene_with_one_previous_scan_each(root):
    _, scenes, descs = root
    samples, plan = select_samples(scenes, descs, total=60, seed=3)
    assert {s.scene_id for s in samples} == {sc.id for sc in scenes}
    for scene_id in {s.scene_id for s in samples}:
        assert len({s.previous_scan for s in samples if s.scene_id == scene_id}) == 1
    assert set(plan["want"]) == set(COARSE_TYPE)  # a quota per fine relation


def test_paper_draws_validation_scenes_a_previous_scan_per_sample_and_a_quota_per_type(root):
    _, scenes, descs = root
    paper = preset("paper")
    samples, plan = select_samples(scenes, descs, total=40, seed=3, protocol=paper)
    valid = {sc.id for sc, s in zip(scenes, SPLITS, strict=True) if s == "validation"}
    assert samples and {s.scene_id for s in samples} <= valid
    assert any(len({s.previous_scan for s in samples if s.scene_id == sid}) > 1 for sid in valid)
    assert set(plan["want"]) == set(COARSE_TYPES)
    per_type = Counter(COARSE_TYPE[s.relation] for s in samples)
    full = [t for t in COARSE_TYPES if sum(plan["available"][t].values()) >= 10]
    assert all(per_type[t] == 10 for t in full)  # 40 / 4 where a type has the candidates
    # the authors' released sampler's reading: training scenes
    train, _ = select_samples(scenes, descs, total=40, seed=3, protocol=preset("paper", split="train"))
    assert train and {s.scene_id for s in train} == {scenes[2].id}


def test_moved_targets_are_the_annotated_rigid_moves(root):
    path, scenes, descs = root
    samples, _ = select_samples(scenes, descs, total=30, seed=1, protocol=preset("paper", targets="moved"))
    index = {r["reference"]: r for e in json.loads((path / "3RScan.json").read_text()) for r in e["scans"]}
    assert samples
    for s in samples:
        rigid = {r["instance_reference"] for r in index[s.previous_scan]["rigid"]}
        assert s.target_status == "moved" and s.target_id in rigid
    anyway, _ = select_samples(scenes, descs, total=30, seed=1, protocol=preset("paper"))
    assert Counter(s.target_status for s in anyway)["static"] > 0


def test_protocol_fields_are_checked_and_described():
    with pytest.raises(ValueError, match="split"):
        SamplingProtocol(split="val")
    with pytest.raises(ValueError, match="unknown protocol"):
        preset("authors")
    assert preset("paper").describe() == "paper"
    assert preset("paper", targets="moved", split="train").describe() == "paper (split train, targets moved)"
    assert preset("cgb").to_dict() == {"name": "cgb", "split": "all", "previous": "scene", "quota": "relation",
                                       "targets": "any"}


def test_build_refuses_a_split_the_root_does_not_have(root, tmp_path):
    from cgb.benchmark.build import build_benchmark

    path, _, _ = root
    with pytest.raises(ValueError, match=r"no scene of split 'validation'.*train 1"):
        build_benchmark(path, tmp_path / "b", n_samples=4, progress=False,
                        scenes=[sc for sc in load_root(path) if sc.split == "train"],
                        protocol=preset("paper"))
