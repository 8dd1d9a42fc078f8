from __future__ import annotations

import csv

import pytest
from tests.benchmark.bench_layouts import living_room, make_scan, obj, scene_of

from cgb.benchmark import descriptions as D
from cgb.benchmark.record import RELATION_PHRASES, RELATIONS, RecordError
from cgb.benchmark.utterances import all_forms, make_utterance
from cgb.perception.oracle.text import parse_query
from cgb.scenes.categories import categories


def _by(descs, relation, target=None):
    return [d for d in descs if d.relation == relation and (target is None or d.target_label == target)]


def _gen(scans, **kw):
    scenes = [scene_of(s) for s in scans]
    kw.setdefault("min_scenes_per_class", 1)
    return D.generate_descriptions(scenes, **kw)


def test_living_room_relations():
    descs = _gen([living_room()])
    closest = [d for d in _by(descs, "closest", "chair") if d.anchor_labels == ["table"]]
    farthest = [d for d in _by(descs, "farthest", "chair") if d.anchor_labels == ["table"]]
    assert [d.target_id for d in closest] == [3] and [d.target_id for d in farthest] == [5]
    assert closest[0].distractor_ids == [4, 5]
    on = _by(descs, "supported_by", "lamp")
    assert [(d.target_id, d.anchor_ids) for d in on] == [(2, [1])]
    assert [(d.target_id, d.anchor_ids) for d in _by(descs, "supporting", "table")] == [(1, [2])]
    btw = [d for d in _by(descs, "between", "plant") if set(d.anchor_labels) == {"sofa", "cabinet"}]
    assert [d.target_id for d in btw] == [8]
    assert all(d.target_label != "wall" and "wall" not in d.anchor_labels for d in descs)
    assert all(d.target_label not in d.anchor_labels for d in descs)
    # plants are 0.3..? from the sofa: the plant at y=3.25 is the closest plant to the sofa
    assert {d.stimulus_id for d in closest} == {"scanA-chair-3-3-4-5"}


def test_margin_drops_close_calls():
    # second chair only 0.1 m farther from the table than the first one
    objs = [obj(1, "table", [0, 0, 0], [1, 1, 0.75]),
            obj(3, "chair", [1.3, 0, 0], [1.8, 0.5, 0.9]), obj(4, "chair", [1.4, 0.6, 0], [1.9, 1.1, 0.9])]
    descs = _gen([make_scan("s", "s", objs)])
    assert not _by(descs, "closest", "chair") and not _by(descs, "farthest", "chair")


def test_distractor_limit():
    chairs = [obj(10 + i, "chair", [2 + i, 0, 0], [2.5 + i, 0.5, 0.9]) for i in range(8)]
    descs = _gen([make_scan("s", "s", [obj(1, "table", [0, 0, 0], [1, 1, 0.75]), *chairs])])
    assert not _by(descs, "closest", "chair")  # 7 distractors > 6
    descs = _gen([make_scan("s", "s", [obj(1, "table", [0, 0, 0], [1, 1, 0.75]), *chairs])], max_distractors=7)
    assert _by(descs, "closest", "chair")


def test_anchor_must_be_unique_and_not_excluded():
    objs = [obj(1, "table", [0, 0, 0], [1, 1, 0.75]), obj(2, "table", [5, 5, 0], [6, 6, 0.75]),
            obj(3, "chair", [1.3, 0, 0], [1.8, 0.5, 0.9]), obj(4, "chair", [3, 0, 0], [3.5, 0.5, 0.9]),
            obj(5, "cup", [0.4, 0.4, 0.75], [0.5, 0.5, 0.85])]
    descs = _gen([make_scan("s", "s", objs)])
    assert all("table" not in d.anchor_labels for d in descs)
    assert all("cup" not in d.anchor_labels for d in descs if d.coarse_type in ("horizontal", "between"))
    assert all("cup" not in d.anchor_labels for d in descs if d.coarse_type in ("vertical", "support"))


def test_uniqueness_per_direction():
    # two pillows on one bed: "the pillow on the bed" is ambiguous, dropped
    bed = obj(1, "bed", [0, 0, 0], [2, 1.6, 0.5])
    p1, p2 = obj(2, "pillow", [0.1, 0.1, 0.5], [0.6, 0.5, 0.65]), obj(3, "pillow", [0.1, 1.0, 0.5], [0.6, 1.4, 0.65])
    descs = _gen([make_scan("s", "s", [bed, p1, p2])])
    assert not _by(descs, "supported_by", "pillow")
    # one pillow on the bed and the other one on the floor: unique
    p3 = obj(3, "pillow", [3.1, 1.0, 0.0], [3.6, 1.4, 0.15])
    descs = _gen([make_scan("s", "s", [bed, p1, p3])])
    assert [d.target_id for d in _by(descs, "supported_by", "pillow")] == [2]


def test_target_classes_frequency_or_change():
    a = living_room("a")
    b = make_scan("b", "b", [obj(1, "table", [0, 0, 0], [1, 1, 0.75]), obj(3, "chair", [1.3, 0, 0], [1.8, 0.5, 0.9])])
    classes = D.class_sets([scene_of(a), scene_of(b)], min_scenes_per_class=2)
    assert "table" in classes.targets and "chair" in classes.targets
    assert "lamp" not in classes.targets and "plant" not in classes.targets
    assert "sofa" in classes.anchors and "cabinet" not in classes.anchors  # extra anchors: large or frequent
    # a lamp that moves between two scans of a scene makes lamp a target class
    moved = living_room("a2", scene_id="a")
    moved.objects[2] = obj(2, "lamp", [0.1, 0.1, 0.76], [0.3, 0.3, 1.2])
    classes = D.class_sets([scene_of(a, moved), scene_of(b)], min_scenes_per_class=2)
    assert "lamp" in classes.targets


def test_change_status_in_descriptions():
    ref = living_room("r")
    re1 = living_room("r1", scene_id="r", shift_chair=0.2)
    scene = scene_of(ref, re1)
    st = D.scan_change_status(scene, "r")
    assert st[3] == "moved" and st[1] == "static"
    descs = D.generate_descriptions([scene], min_scenes_per_class=1)
    d = next(d for d in descs if d.scan_id == "r" and d.relation == "closest" and d.anchor_labels == ["table"])
    assert d.target_status == "moved" and d.anchor_status == ["static"]


def test_every_template_parses():
    names = sorted(categories())
    for relation in RELATIONS:
        anchors = ["coffee table", "tv stand"] if relation == "between" else ["coffee table"]
        forms = all_forms(relation, "office chair", anchors)
        expected = len(RELATION_PHRASES[relation]) * 4 if relation != "between" else 4
        assert len(set(forms)) == expected
        for u in forms:
            p = parse_query(u)
            assert p is not None, u
            assert (p.target, p.anchors, p.relation) == ("office chair", anchors, relation), u
    # every category survives as target and anchor of the longest phrase
    for name in names:
        p = parse_query(make_utterance("supported_by", name, ["dresser"], key=name))
        assert p is not None and p.target == name and p.relation == "supported_by", name
        p = parse_query(f"the {name} between the {name} and the sofa")
        assert p is not None and p.anchors == [name, "sofa"], name


def test_determinism_and_csv_round_trip(tmp_path):
    a, b = _gen([living_room()], seed=3), _gen([living_room()], seed=3)
    assert [d.utterance for d in a] == [d.utterance for d in b]
    path = tmp_path / "descriptions.csv"
    D.write_descriptions_csv(path, a)
    back = D.read_descriptions_csv(path)
    assert [x.__dict__ for x in back] == [x.__dict__ for x in a]
    with path.open() as f:
        header = next(csv.reader(f))
    assert header[:10] == ["scan_id", "target_id", "distractor_ids", "utterance", "stimulus_id",
                           "coarse_reference_type", "reference_type", "instance_type", "anchors_types",
                           "anchor_ids"]
    text = path.read_text().splitlines()
    text[2] = text[2].replace(text[2].split(",")[1], "x", 1)
    path.write_text("\n".join(text) + "\n")
    with pytest.raises(RecordError, match=r"line 3: field 'target_id'"):
        D.read_descriptions_csv(path)


def test_scan_without_objects_gives_nothing():
    assert _gen([make_scan("empty", "empty", [obj(1, "wall", [0, 0, 0], [1, 0.1, 2])])]) == []


def test_between_puts_the_nearer_anchor_first():
    room = living_room()
    room.objects[8] = obj(8, "plant", [0.2, 3.25, 0], [0.7, 3.75, 0.6])  # 0.3 m from the cabinet
    descs = _gen([room])
    btw = [d for d in _by(descs, "between", "plant") if set(d.anchor_labels) == {"sofa", "cabinet"}]
    assert [d.anchor_labels for d in btw] == [["cabinet", "sofa"]]
    assert btw[0].anchor_ids == [7, 6]
    assert parse_query(btw[0].utterance).anchors == ["cabinet", "sofa"]
