from __future__ import annotations

import csv
import re

import pytest
from tests.benchmark.bench_layouts import living_room, make_scan, obj, scene_of

from cgb.benchmark import descriptions as D
from cgb.benchmark.record import RecordError
from cgb.benchmark.sr3d_format import decode_stimulus_id, stimulus_id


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


def test_determinism_and_csv_round_trip(tmp_path):
    a, b = _gen([living_room()], seed=3), _gen([living_room()], seed=3)
    assert [d.utterance for d in a] == [d.utterance for d in b]
    path = tmp_path / "descriptions.csv"
    D.write_descriptions_csv(path, a)
    back = D.read_descriptions_csv(path)
    assert [x.__dict__ for x in back] == [x.__dict__ for x in a]
    text = path.read_text().splitlines()
    text[2] = text[2].replace("," + str(a[1].target_id) + ",", ",x,", 1)
    path.write_text("\n".join(text) + "\n")
    with pytest.raises(RecordError, match=r"line 3: field 'target_id'"):
        D.read_descriptions_csv(path)


SR3D_HEADER = ["assignmentid", "scan_id", "stimulus_id", "instance_type", "target_id", "distractor_ids",
               "utterance", "tokens", "anchor_ids", "reference_type", "coarse_reference_type",
               "anchors_types", "dataset", "mentions_target_class"]


def test_csv_reads_like_sr3d(tmp_path):
    """What a ReferIt3D-style loader does: csv rows, ``ast.literal_eval`` on the list columns."""
    import ast

    descs = _gen([living_room("3b7b33a9-1b11-283e-9b02-e8f35f6ba24c")], style="sr3d")
    path = tmp_path / "descriptions.csv"
    D.write_descriptions_csv(path, descs)
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
        f.seek(0)
        header = next(csv.reader(f))
    assert header[:14] == SR3D_HEADER
    assert len(rows) == len(descs) and [r["assignmentid"] for r in rows] == [str(i) for i in range(len(rows))]
    for r, d in zip(rows, descs, strict=True):
        assert ast.literal_eval(r["tokens"]) == r["utterance"].lower().split()
        assert ast.literal_eval(r["distractor_ids"]) == d.distractor_ids
        assert ast.literal_eval(r["anchor_ids"]) == d.anchor_ids
        assert ast.literal_eval(r["anchors_types"]) == d.anchor_labels
        assert r["anchors_types"].startswith("['") or r["anchors_types"] == "[]"  # Python literal, not JSON
        assert r["mentions_target_class"] == "True" and r["dataset"] == "sr3d"
        assert r["reference_type"] == d.relation and r["coarse_reference_type"] == d.coarse_type
        assert r["instance_type"] in r["utterance"]
        # the stimulus id of a UUID scan decodes from the right (ReferIt3D's split would not)
        scan, label, n, tid, distractors = decode_stimulus_id(r["stimulus_id"])
        assert (scan, label, n, tid, distractors) == (d.scan_id, d.target_label, 1 + len(d.distractor_ids),
                                                      d.target_id, d.distractor_ids)
    assert {r["reference_type"] for r in rows} >= {"supported_by", "closest", "between"}


@pytest.mark.parametrize("sid, parts", [
    ("scene0000_00-chair-3-5-6-7", ("scene0000_00", "chair", 3, 5, [6, 7])),
    ("3b7b33a9-1b11-283e-9b02-e8f35f6ba24c-tv_stand-1-12", ("3b7b33a9-1b11-283e-9b02-e8f35f6ba24c",
                                                            "tv stand", 1, 12, [])),
    ("0cac7578-8d6f-2d13-8c2d-bfa7a04f8af3-chair-3-2-1-7", ("0cac7578-8d6f-2d13-8c2d-bfa7a04f8af3",
                                                            "chair", 3, 2, [1, 7])),
    ("synth-000-ref-table-2-8-9", ("synth-000-ref", "table", 2, 8, [9])),
])
def test_decode_stimulus_id(sid, parts):
    assert decode_stimulus_id(sid) == parts
    assert stimulus_id(parts[0], parts[1], parts[3], parts[4]) == sid


@pytest.mark.parametrize("bad", ["chair-1-2", "scan-chair-3-1", "scan-chair-x-1", ""])
def test_decode_stimulus_id_rejects(bad):
    with pytest.raises(ValueError, match="stimulus id"):
        decode_stimulus_id(bad)


def test_wording_conditions_pick_sr3d_sets():
    room = living_room()
    del room.objects[2]  # the lamp on the table lies in the table-chair hull (Sr3D: not next to)
    descs = _gen([room], style="sr3d")
    # chair 3 is 0.3 m from the table with nothing in between: "next to" / "beside"
    [near] = [d for d in _by(descs, "closest", "chair") if d.anchor_labels == ["table"]]
    assert " next to the table" in near.utterance or " beside the table" in near.utterance
    # the farthest chair never gets the next-to words
    assert all(" next to " not in d.utterance and " beside " not in d.utterance
               for d in _by(descs, "farthest"))
    # plant 8 sits on the line between sofa and cabinet: "in the middle of" / "in the center of"
    [btw] = [d for d in _by(descs, "between", "plant") if set(d.anchor_labels) == {"sofa", "cabinet"}]
    assert re.search(r" in the (middle|center) of the (sofa|cabinet) and the (sofa|cabinet)$", btw.utterance)
    with_lamp = [d for d in _by(_gen([living_room()], style="sr3d"), "closest", "chair")
                 if d.anchor_labels == ["table"]]
    assert [d.target_id for d in with_lamp] == [3]
    assert " next to " not in with_lamp[0].utterance and " beside " not in with_lamp[0].utterance


def test_scan_without_objects_gives_nothing():
    assert _gen([make_scan("empty", "empty", [obj(1, "wall", [0, 0, 0], [1, 0.1, 2])])]) == []


def test_between_puts_the_nearer_anchor_first():
    room = living_room()
    room.objects[8] = obj(8, "plant", [0.2, 3.25, 0], [0.7, 3.75, 0.6])  # 0.3 m from the cabinet
    descs = _gen([room])
    btw = [d for d in _by(descs, "between", "plant") if set(d.anchor_labels) == {"sofa", "cabinet"}]
    assert [d.anchor_labels for d in btw] == [["cabinet", "sofa"]]
    assert btw[0].anchor_ids == [7, 6]
    assert btw[0].utterance.endswith("the cabinet and the sofa")
