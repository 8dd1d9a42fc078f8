from __future__ import annotations

import pytest
from tests.benchmark.bench_layouts import living_room, scene_of

from cgb.benchmark import samples as S
from cgb.benchmark.descriptions import generate_descriptions
from cgb.benchmark.record import RELATIONS, RecordError


def _scenes():
    out = []
    for k in range(3):
        ref = living_room(f"r{k}")
        moved = living_room(f"r{k}a", scene_id=f"r{k}", shift_chair=0.1 * (k + 1))
        still = living_room(f"r{k}b", scene_id=f"r{k}")
        out.append(scene_of(ref, moved, still))
    return out


def test_quotas():
    assert S.quotas(None, 250) == {"closest": 36, "farthest": 36, "above": 36, "below": 36,
                                   "supported_by": 36, "supporting": 35, "between": 35}
    assert sum(S.quotas(None, 250).values()) == 250
    assert S.quotas(3, 0) == dict.fromkeys(RELATIONS, 3)
    assert S.quotas({"between": 2}, 0)["between"] == 2
    with pytest.raises(ValueError):
        S.quotas({"left": 1}, 0)


def test_distance_rule_and_statuses():
    scenes = _scenes()
    descs = generate_descriptions(scenes, min_scenes_per_class=1)
    cands = S.candidates(scenes, descs)
    assert cands and all(c.current_scan == c.scene_id for c in cands)
    # the farthest chair is 3 m from the table: never a sample with max distance 1.5 m
    assert not [c for c in cands if c.relation == "farthest" and c.anchor_labels == ["table"]]
    assert [c for c in S.candidates(scenes, descs, max_anchor_distance=5.0)
            if c.relation == "farthest" and c.anchor_labels == ["table"]]
    for c in cands:
        scene = next(s for s in scenes if s.id == c.scene_id)
        assert c.previous_scan in {s.id for s in scene.rescans}
        st = scene.status(c.previous_scan, c.current_scan)
        assert c.target_status == st[c.target_id].value
        assert c.gt_box.to_list() == scene.reference.objects[c.target_id].box.to_list()


def test_make_samples_quota_mix_and_determinism(tmp_path):
    scenes = _scenes()
    descs = generate_descriptions(scenes, min_scenes_per_class=1)
    pools = {r: sum(c.relation == r for c in S.candidates(scenes, descs)) for r in RELATIONS}
    got = S.make_samples(scenes, descs, per_relation={"closest": 2, "supported_by": 1}, seed=1)
    assert sorted(s.relation for s in got) == ["closest", "closest", "supported_by"]
    balanced = S.make_samples(scenes, descs, total=14, seed=1)
    assert len(balanced) == min(14, sum(pools.values()))
    assert len({s.sample_id for s in balanced}) == len(balanced)
    assert len({(s.current_scan, s.target_id, s.relation, tuple(s.anchor_ids)) for s in balanced}) == len(balanced)
    mix = S.sample_mix(balanced)
    assert set(mix["instance"]) == {"unique", "multiple"}
    again = S.make_samples(scenes, descs, total=14, seed=1)
    a, b = tmp_path / "a.jsonl", tmp_path / "b.jsonl"
    S.write_samples(a, balanced)
    S.write_samples(b, again)
    assert a.read_bytes() == b.read_bytes()
    assert [s.to_json() for s in S.read_samples(a)] == [s.to_json() for s in balanced]


def test_changed_and_static_targets_both_present():
    scenes = _scenes()
    descs = generate_descriptions(scenes, min_scenes_per_class=1)
    # force S_p = the rescan with the moved chair by dropping the static one
    for sc in scenes:
        sc.rescans = sc.rescans[:1]
    got = S.make_samples(scenes, descs, per_relation={"closest": 3, "supported_by": 3}, seed=0)
    mix = S.sample_mix(got)
    assert mix["target"].get("changed", 0) >= 1 and mix["target"].get("static", 0) >= 1


def test_read_samples_errors(tmp_path):
    scenes = _scenes()
    got = S.make_samples(scenes, generate_descriptions(scenes, min_scenes_per_class=1), total=3)
    p = tmp_path / "samples.jsonl"
    S.write_samples(p, got)
    p.write_text(p.read_text() + "{not json\n")
    with pytest.raises(RecordError, match=rf"{p.name}: line {len(got) + 1}"):
        S.read_samples(p)
    p.write_text(got[0].to_json() + "\n" + got[0].to_json() + "\n")
    with pytest.raises(RecordError, match="duplicate"):
        S.read_samples(p)


def _avail(u, m):
    return {r: {"unique": u.get(r, 0), "multiple": m.get(r, 0)} for r in RELATIONS}


PLENTY = _avail(dict.fromkeys(RELATIONS[2:], 100), dict.fromkeys(RELATIONS, 100))  # closest/farthest: multiple only


def test_unique_count():
    assert [S.unique_count(n) for n in (250, 50, 48, 14, 5, 1, 0)] == [150, 30, 29, 8, 3, 1, 0]


def test_plan_is_the_papers_mix():
    plan = S.plan_composition(PLENTY, 250)
    want = plan["want"]
    assert sum(w["unique"] for w in want.values()) == 150
    assert sum(w["multiple"] for w in want.values()) == 100
    assert {r: w["unique"] + w["multiple"] for r, w in want.items()} == S.quotas(None, 250)
    assert want["closest"]["unique"] == want["farthest"]["unique"] == 0  # Sr3D: two instances needed
    uniques = [want[r]["unique"] for r in RELATIONS[2:]]
    assert max(uniques) - min(uniques) <= 1 and plan["short"] == {}


def test_plan_scarce_relation_hands_over_and_is_reported():
    avail = {r: dict(v) for r, v in PLENTY.items()}
    avail["supporting"] = {"unique": 10, "multiple": 5}
    plan = S.plan_composition(avail, 250)
    want = plan["want"]
    assert want["supporting"] == {"unique": 10, "multiple": 5}
    assert sum(w["unique"] + w["multiple"] for w in want.values()) == 250
    assert sum(w["unique"] for w in want.values()) == 150
    assert plan["short"] == {"supporting": {"samples": 20}}
    others = [want[r]["unique"] + want[r]["multiple"] for r in RELATIONS if r != "supporting"]
    assert max(others) - min(others) <= 1  # the 20 went evenly to the others


def test_plan_too_few_uniques_keeps_the_total():
    avail = _avail({"between": 40}, dict.fromkeys(RELATIONS, 100))
    plan = S.plan_composition(avail, 250)
    got_u = sum(w["unique"] for w in plan["want"].values())
    # per-relation evenness first: between keeps its 35 even if it has 40 uniques
    assert got_u == 35 and sum(w["unique"] + w["multiple"] for w in plan["want"].values()) == 250
    assert plan["short"] == {"all": {"unique": 115}}


def test_plan_explicit_quota_and_empty():
    plan = S.plan_composition(PLENTY, 0, {"closest": 4, "between": 6})
    assert {r: w["unique"] + w["multiple"] for r, w in plan["want"].items() if w["unique"] + w["multiple"]} == \
        {"closest": 4, "between": 6}
    assert plan["want"]["between"]["unique"] == 6 and plan["want"]["closest"]["unique"] == 0
    empty = S.plan_composition(_avail({}, {}), 250)
    assert all(w == {"unique": 0, "multiple": 0} for w in empty["want"].values())
    assert empty["short"]["all"] == {"unique": 150, "multiple": 100}


@pytest.mark.slow
def test_synthetic_rooms_fill_the_papers_mix():
    """10 generated scenes give 100 samples as 60 unique / 40 multiple with every relation even.

    (The done-when measurement is 20 scenes and 250 samples: see docs/benchmark-construction.md.)
    """
    from cgb.scenes.synthetic.generator import generate_scenes

    scenes = generate_scenes(10, 0)
    descs = generate_descriptions(scenes, min_scenes_per_class=4)
    got, plan = S.select_samples(scenes, descs, total=100, seed=0)
    mix = S.sample_mix(got)
    assert len(got) == 100 and mix["instance"] == {"unique": 60, "multiple": 40}
    assert plan["short"] == {}
    per = {r: c["unique"] + c["multiple"] for r, c in mix["relation_instance"].items()}
    assert set(per) == set(RELATIONS) and max(per.values()) - min(per.values()) <= 1, per
    assert all(c["unique"] > 0 for r, c in mix["relation_instance"].items() if r not in ("closest", "farthest"))
