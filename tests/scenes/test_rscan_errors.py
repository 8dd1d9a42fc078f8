"""Malformed 3RScan-layout input gives ``DatasetError`` naming the file and field; skip_bad."""

from __future__ import annotations

import json
import shutil

import pytest

from cgb.scenes import load_root
from cgb.scenes.rscan.plyio import read_ply, write_ply
from cgb.scenes.rscan.reader import DatasetError, validate_scan_id
from cgb.scenes.rscan.writer import write_root

REF, RE = "scene0_ref", "scene0_re1"


@pytest.fixture
def root(tmp_path, history):
    """Two scenes (the second a renamed copy of the first)."""
    write_root(tmp_path, [history])
    shutil.copytree(tmp_path / REF, tmp_path / "scene1_ref")
    shutil.copytree(tmp_path / RE, tmp_path / "scene1_re1")
    index = json.loads((tmp_path / "3RScan.json").read_text())
    second = json.loads(json.dumps(index[0]).replace("scene0_", "scene1_"))
    (tmp_path / "3RScan.json").write_text(json.dumps([index[0], second]))
    objs = json.loads((tmp_path / "objects.json").read_text())
    objs["scans"] += json.loads(json.dumps(objs["scans"]).replace("scene0_", "scene1_"))
    (tmp_path / "objects.json").write_text(json.dumps(objs))
    return tmp_path


def edit_index(root, fn):
    index = json.loads((root / "3RScan.json").read_text())
    fn(index)
    (root / "3RScan.json").write_text(json.dumps(index))


def expect(root, *fragments):
    with pytest.raises(DatasetError) as e:
        load_root(root)
    for f in fragments:
        assert f in str(e.value), (f, str(e.value))
    return e.value


def test_root_loads(root):
    assert [s.id for s in load_root(root)] == [REF, "scene1_ref"]


@pytest.mark.parametrize("name", ["semseg.v2.json", "labels.instances.annotated.v2.ply", "mesh.refined.v2.obj"])
def test_missing_scan_file(root, name):
    (root / RE / name).unlink()
    err = expect(root, str(root / RE / name), "missing file")
    assert err.path == str(root / RE / name)


def test_missing_root_files(root, tmp_path_factory):
    (root / "objects.json").unlink()
    expect(root, "objects.json", "missing file")
    with pytest.raises(DatasetError, match="does not exist"):
        load_root(tmp_path_factory.mktemp("x") / "nope")


def test_truncated_json(root):
    text = (root / "3RScan.json").read_text()
    (root / "3RScan.json").write_text(text[: len(text) // 2])
    expect(root, "3RScan.json", "line 1 column", "truncated")
    good = (root / RE / "semseg.v2.json").read_text()
    (root / RE / "semseg.v2.json").write_text(good[:-10])
    (root / "3RScan.json").write_text(text)
    expect(root, str(root / RE / "semseg.v2.json"), "invalid or truncated JSON")


ROW_MAJOR_BY_MISTAKE = [1, 0, 0, 0.5, 0, 1, 0, 0.2, 0, 0, 1, 0, 0, 0, 0, 1]  # last row 0.5 0.2 0 1


@pytest.mark.parametrize("bad", [list(range(15)), [float("nan")] + [0.0] * 15, ["a"] * 16, None,
                                 {"a": 1}, ROW_MAJOR_BY_MISTAKE])
def test_bad_transform(root, bad):
    edit_index(root, lambda ix: ix[0]["scans"][0].update(transform=bad))
    expect(root, "3RScan.json", "[0].scans[0].transform")


def test_bad_rigid_transform(root):
    edit_index(root, lambda ix: ix[0]["scans"][0]["rigid"][0].update(transform=[1, 2, 3]))
    expect(root, "3RScan.json", "[0].scans[0].rigid[0].transform", "16 finite numbers")


def test_ply_without_object_id(root):
    path = root / RE / "labels.instances.annotated.v2.ply"
    ply = read_ply(path)
    write_ply(path, {k: v for k, v in ply.vertex.items() if k != "objectId"}, ply.faces)
    expect(root, str(path), "objectId", "missing")


def test_object_id_unknown_to_semseg(root):
    path = root / RE / "semseg.v2.json"
    sem = json.loads(path.read_text())
    sem["segGroups"] = [g for g in sem["segGroups"] if g["objectId"] != 14]
    path.write_text(json.dumps(sem))
    expect(root, "labels.instances.annotated.v2.ply", "objectId", "[14]", "semseg.v2.json")


def test_truncated_binary_ply(root):
    path = root / RE / "labels.instances.annotated.v2.ply"
    path.write_bytes(path.read_bytes()[:-500])
    expect(root, str(path), "truncated")


def test_bad_obj_index(root):
    path = root / RE / "mesh.refined.v2.obj"
    path.write_text(path.read_text() + "f 1 2 99999\n")
    expect(root, str(path), "f", "out of range")


@pytest.mark.parametrize("bad", ["../escape", "a/b", "a\\b", "", "..", None, 5])
def test_bad_scan_ids(root, bad):
    good = (root / "3RScan.json").read_text()
    edit_index(root, lambda ix: ix[0]["scans"][0].update(reference=bad))
    expect(root, "3RScan.json", "[0].scans[0].reference")
    (root / "3RScan.json").write_text(good)
    edit_index(root, lambda ix: ix[1].update(reference=bad))
    expect(root, "3RScan.json", "[1].reference")


def test_validate_scan_id():
    assert validate_scan_id("0cac7578-8d6f-2d13-8c2d-bfa7a04f8af3", "f", "x")
    with pytest.raises(DatasetError, match="unsafe"):
        validate_scan_id("x/../../etc", "f", "x")


def test_skip_bad_reports_and_keeps_the_rest(root):
    (root / RE / "semseg.v2.json").write_text("{")  # bad rescan of scene 0
    (root / "scene1_ref" / "mesh.refined.v2.obj").unlink()  # bad reference of scene 1
    edit_index(root, lambda ix: ix.append({"reference": "../x", "scans": []}))
    with pytest.raises(DatasetError):
        load_root(root)
    report: list = []
    with pytest.warns(UserWarning, match="skipping bad scan"):
        scenes = load_root(root, skip_bad=True, report=report)
    assert [s.id for s in scenes] == [REF]
    assert scenes[0].rescans == [] and RE not in scenes[0].annotated
    assert len(report) == 3 and all(isinstance(e, DatasetError) for e in report)
    assert "semseg.v2.json" in report[0].path and "scene1_ref" in report[1].path
    assert "[2].reference" in str(report[2])


def test_scene_index_iter_and_load_scene(root):
    from cgb.scenes.rscan.reader import iter_scenes, load_scene, scene_index

    assert scene_index(root) == [{"reference": REF, "type": "train", "rescans": [RE]},
                                 {"reference": "scene1_ref", "type": "train", "rescans": ["scene1_re1"]}]
    it = iter_scenes(root)
    first = next(it)
    assert first.id == REF and next(it).id == "scene1_ref"
    assert load_scene(root, "scene1_ref").rescans[0].id == "scene1_re1"
    with pytest.raises(KeyError):
        load_scene(root, "missing")
    edit_index(root, lambda ix: ix[1].update(reference="../x"))
    with pytest.raises(DatasetError, match=r"\[1\].reference"):
        scene_index(root)
