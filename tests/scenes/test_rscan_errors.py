"""Malformed 3RScan-layout input gives ``DatasetError`` naming the file and field; skip_bad."""

from __future__ import annotations

import json
import shutil

import numpy as np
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


# --- damaged files (issue 17): each gives a DatasetError naming the file and field ---------------

LABELS, MESH = "labels.instances.annotated.v2.ply", "mesh.refined.v2.obj"


def _replace_once(path, old: bytes, new: bytes):
    raw = path.read_bytes()
    assert old in raw
    path.write_bytes(raw.replace(old, new, 1))


@pytest.mark.parametrize("count", ["abc", "-5", "7.5", "0x10"])
def test_ply_bad_vertex_count(root, count):
    path = root / RE / LABELS
    n = read_ply(path).count
    _replace_once(path, f"element vertex {n}\n".encode(), f"element vertex {count}\n".encode())
    expect(root, str(path), "element vertex", "non-negative integer", repr(count))


def test_ascii_ply_bad_face_row(tmp_path):
    path = tmp_path / "a.ply"
    path.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                    "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
                    "0 0 0\n1 0 0\n0 1 0\n3 0 1\n")
    with pytest.raises(DatasetError, match=r"a.ply: face 0: expected 'n i1 .. in'"):
        read_ply(path)


@pytest.mark.parametrize("value", [float("nan"), float("inf"), float("-inf")])
def test_ply_non_finite_vertex(root, value):
    path = root / RE / LABELS
    ply = read_ply(path)
    ply.vertex["y"][5] = value
    write_ply(path, ply.vertex, ply.faces)
    expect(root, str(path), "vertex y", "non-finite", "vertex 5")


@pytest.mark.parametrize("token", ["nan", "inf", "-inf", "NaN"])
def test_obj_non_finite_vertex(root, token):
    path = root / RE / MESH
    lines = path.read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.startswith("v "))
    parts = lines[k].split()
    lines[k + 2] = " ".join([parts[0], parts[1], token, *parts[3:]])
    path.write_text("\n".join(lines) + "\n")
    expect(root, str(path), ": v:", "non-finite", "vertex 3")


def test_obj_non_finite_texture_coordinate(tmp_path):
    path = tmp_path / "m.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt nan 0\nvt 0 1\nf 1/1 2/2 3/3\n")
    from cgb.scenes.rscan.objio import read_obj

    with pytest.raises(DatasetError, match=r"m.obj: vt: non-finite"):
        read_obj(path)


@pytest.mark.parametrize("scans", [5, "abc", {"reference": RE}, True])
def test_scans_not_a_list(root, scans):
    edit_index(root, lambda ix: ix[0].update(scans=scans))
    expect(root, "3RScan.json", "[0].scans", "expected a list of rescans")


def _png_header_only(path, width: int, height: int) -> None:
    """A PNG whose header claims ``width`` x ``height`` (the pixel data is a stub)."""
    import struct
    import zlib

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 64))
                     + chunk(b"IEND", b""))


def _textured(root, texture_name: str = "tex.png") -> None:
    """Give scan RE a material naming ``texture_name`` and one UV per face corner."""
    path = root / RE / MESH
    out, n = ["mtllib mesh.refined.mtl"], 0
    for ln in path.read_text().splitlines():
        if ln.startswith("f "):
            out.append("f " + " ".join(f"{i}/{n + k + 1}" for k, i in enumerate(ln.split()[1:])))
            n += 3
        else:
            out.append(ln)
    path.write_text("\n".join(out + ["vt 0.5 0.5"] * n) + "\n")
    (root / RE / "mesh.refined.mtl").write_text(f"newmtl m\nmap_Kd {texture_name}\n")


def test_decompression_bomb_texture(root):
    _textured(root)
    _png_header_only(root / RE / "tex.png", 30000, 30000)
    expect(root, str(root / RE / "tex.png"), "texture too large", "900000000 pixels")


def test_garbage_texture(root):
    _textured(root)
    (root / RE / "tex.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 40)
    expect(root, str(root / RE / "tex.png"), "cannot read texture")


def _transform(root, fn, rigid: bool = False):
    def edit(ix):
        entry = ix[0]["scans"][0]["rigid"][0] if rigid else ix[0]["scans"][0]
        m = np.asarray(entry["transform"], float).reshape(4, 4).T
        fn(m)
        entry["transform"] = m.T.reshape(-1).tolist()
    edit_index(root, edit)


def _scale(m, s=1000.0):
    m[:3, :3] *= s


def _flatten(m):
    m[:3, 2] = 0.0


def _mirror(m):
    m[:3, 0] *= -1


def _shear(m):
    m[0, 1] += 0.01


@pytest.mark.parametrize("damage,what", [(_scale, "up to 1e+06"), (_flatten, "det 0"), (_mirror, "a mirror"),
                                         (_shear, "up to 0.01")])
def test_transform_must_be_rigid(root, damage, what):
    _transform(root, damage)
    expect(root, "3RScan.json", "[0].scans[0].transform", "not a rigid transform", what)


def test_rigid_instance_transform_must_be_rigid(root):
    _transform(root, _scale, rigid=True)
    expect(root, "3RScan.json", "[0].scans[0].rigid[0].transform", "not a rigid transform")


def test_nearly_rigid_transform_is_accepted(root):
    _transform(root, lambda m: m.__setitem__((slice(0, 3), slice(0, 3)), m[:3, :3] * (1 + 2e-5)))
    assert [s.id for s in load_root(root)[0].scans] == [REF, RE]


@pytest.mark.filterwarnings("ignore:.*mapping objectIds by nearest vertex")
def test_scan_beyond_a_plausible_extent(root):
    path = root / RE / MESH
    text = path.read_text()
    k = text.index("v ")
    path.write_text(text[:k] + "v 5000 0 0 0.5 0.5 0.5\n" + text[k:])
    path.write_text(path.read_text().replace("\nf ", "\nf 1 2 3\nf ", 1))
    err = expect(root, str(path), "beyond 100 m", "scale or unit error", "3RScan.json [0].scans[0].transform")
    assert err.field == "v"


def test_rescan_equal_to_its_reference(root):
    edit_index(root, lambda ix: ix[0]["scans"][0].update(reference=REF))
    expect(root, "3RScan.json", "[0].scans[0].reference", "scene's own reference scan")


def test_scene_listed_twice(root):
    edit_index(root, lambda ix: ix.append(ix[0]))
    expect(root, "3RScan.json", "[2].reference", f"scan {REF!r} is already listed at [0].reference")


def test_rescan_in_two_scenes(root):
    edit_index(root, lambda ix: ix[1]["scans"][0].update(reference=RE))
    expect(root, "3RScan.json", "[1].scans[0].reference", "already listed at [0].scans[0].reference")


def test_skip_bad_lists_every_failure_whatever_its_kind(root, monkeypatch):
    """Each bad scan is left out and listed once, also when the failure is not a DatasetError."""
    import cgb.scenes.rscan.reader as reader
    from cgb.scenes.rscan.reader import scene_index

    real = reader.read_ply

    def flaky(path):
        if "scene1_re1" in str(path):
            raise ZeroDivisionError("injected")
        return real(path)

    monkeypatch.setattr(reader, "read_ply", flaky)
    _transform(root, _scale)
    edit_index(root, lambda ix: ix.extend([ix[0], {"reference": "scene2_ref", "scans": 5}]))
    report: list = []
    with pytest.warns(UserWarning, match="skipping bad scan"):
        scenes = load_root(root, skip_bad=True, report=report)
    assert [(s.id, [r.id for r in s.rescans]) for s in scenes] == [(REF, []), ("scene1_ref", [])]
    text = [str(e) for e in report]
    assert len(text) == 4, text
    assert "[0].scans[0].transform: not a rigid transform" in text[0]
    assert text[1].startswith(str(root / "scene1_re1")) and "ZeroDivisionError: injected" in text[1]
    assert "[2].reference" in text[2] and "already listed" in text[2]
    assert "[3].scans: expected a list" in text[3]
    with pytest.raises(DatasetError, match="already listed"):
        scene_index(root)
    listed: list = []
    assert [e["reference"] for e in scene_index(root, skip_bad=True, report=listed)] == [REF, "scene1_ref"]
    assert len(listed) == 2


@pytest.mark.parametrize("damage", ["ply_count", "scans", "scale", "twice"])
def test_inspect_prints_one_line(root, damage):
    from typer.testing import CliRunner

    from cgb.cli import app

    if damage == "ply_count":
        path = root / RE / LABELS
        _replace_once(path, f"element vertex {read_ply(path).count}\n".encode(), b"element vertex abc\n")
    elif damage == "scans":
        edit_index(root, lambda ix: ix[0].update(scans=5))
    elif damage == "scale":
        _transform(root, _scale)
    else:
        edit_index(root, lambda ix: ix.append(ix[0]))
    r = CliRunner().invoke(app, ["inspect", str(root)])
    assert r.exit_code == 2, r.output
    assert r.stderr.count("\n") == 1 and r.stderr.startswith("error: ") and str(root) in r.stderr, r.stderr
    assert "Traceback" not in r.output
    r = CliRunner().invoke(app, ["inspect", str(root), "--skip-bad"])
    assert r.exit_code == 0 and r.stderr.startswith("skipped: ") and r.stderr.count("\n") == 1, r.output


@pytest.mark.parametrize("where,nth,bad,kept", [
    ("standardizing_transform", 2, "scene1_ref", {REF: [RE]}),  # scene 1's reference: its scene goes
    ("_build_scan", 4, "scene1_re1", {REF: [RE], "scene1_ref": []}),
    ("annotated_changes", 2, "scene1_re1", {REF: [RE], "scene1_ref": []}),
])
def test_any_failure_while_building_a_scan_names_it(root, monkeypatch, where, nth, bad, kept):
    import cgb.scenes.rscan.reader as reader

    real, calls = getattr(reader, where), {"n": 0}

    def broken(*a, **kw):
        calls["n"] += 1
        if calls["n"] == nth:
            raise IndexError("injected")
        return real(*a, **kw)

    monkeypatch.setattr(reader, where, broken)
    report: list = []
    with pytest.warns(UserWarning):
        scenes = load_root(root, skip_bad=True, report=report)
    assert {s.id: [r.id for r in s.rescans] for s in scenes} == kept
    assert len(report) == 1 and "cannot read scan (IndexError: injected)" in str(report[0])
    assert report[0].path == str(root / bad)
