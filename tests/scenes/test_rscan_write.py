"""``write_root`` -> ``load_root`` round trips, and T_s recovery from rotated native frames."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cgb.geometry import OrientedBox
from cgb.scenes import ChangeStatus, load_root
from cgb.scenes.rscan.plyio import read_ply
from cgb.scenes.rscan.writer import column_major, kabsch, write_root


def test_round_trip_objects_statuses_and_metadata(tmp_path, history):
    history.reference.objects[10].obb = OrientedBox([0.0, 0.0, 0.375], [1.2, 0.8, 0.75], 0.0)
    write_root(tmp_path, [history], splits={history.id: "test"})
    index = json.loads((tmp_path / "3RScan.json").read_text())
    assert index[0]["type"] == "test" and index[0]["scans"][0]["removed"] == [13]
    assert [r["instance_reference"] for r in index[0]["scans"][0]["rigid"]] == [12]
    [scene] = load_root(tmp_path)
    assert [s.id for s in scene.scans] == [s.id for s in history.scans]
    for want, got in zip(history.scans, scene.scans, strict=True):
        assert set(got.objects) == set(want.objects)
        assert np.allclose(got.to_standard, want.to_standard, atol=1e-6)
        for oid, o in want.objects.items():
            g = got.objects[oid]
            assert g.label == o.label
            assert np.allclose(g.box.center, o.box.center, atol=1e-3)
            assert np.allclose(g.box.size, o.box.size, atol=1e-3)
            if o.front_yaw is not None:
                assert math.remainder(g.front_yaw - o.front_yaw, 2 * math.pi) == pytest.approx(0, abs=1e-6)
        assert np.array_equal(got.mesh.vertex_colors, want.mesh.vertex_colors)
        assert np.array_equal(got.mesh.faces, want.mesh.faces)
    assert scene.reference.objects[10].attributes == {"color": ["red"]}
    obb = scene.reference.objects[10].obb
    assert np.allclose(obb.size, [1.2, 0.8, 0.75], atol=1e-6) and abs(math.remainder(obb.yaw, math.pi)) < 1e-6
    expected = {10: ChangeStatus.STATIC, 11: ChangeStatus.STATIC, 12: ChangeStatus.MOVED,
                13: ChangeStatus.REMOVED, 14: ChangeStatus.ADDED}
    assert scene.annotated["scene0_re1"] == expected
    assert scene.status("scene0_ref", "scene0_re1") == expected == history.status("scene0_ref", "scene0_re1")


def test_files_are_native_and_same_vertex_order(tmp_path, history):
    write_root(tmp_path, [history])
    ply = read_ply(tmp_path / "scene0_re1" / "labels.instances.annotated.v2.ply")
    native = np.stack([ply.vertex[k] for k in "xyz"], axis=1)
    to_native = np.linalg.inv(history.rescans[0].to_standard)
    want = history.rescans[0].mesh.vertices @ to_native[:3, :3].T + to_native[:3, 3]
    assert np.allclose(native, want, atol=1e-5)
    assert np.array_equal(ply.vertex["objectId"], history.rescans[0].mesh.vertex_object_ids)
    assert not list(tmp_path.rglob("*.tmp"))  # atomic writes leave no temp files


@pytest.mark.parametrize("ref_yaw,rescan_yaw", [(-40.0, 40.0), (0.0, 17.0), (33.0, -7.5), (39.9, -39.9)])
def test_standardized_frame_recovered(tmp_path, history_factory, ref_yaw, rescan_yaw):
    h = history_factory(ref_yaw, rescan_yaw)
    write_root(tmp_path, [h])
    [scene] = load_root(tmp_path)
    for want, got in zip(h.scans, scene.scans, strict=True):
        a, b = want.to_standard, got.to_standard
        angle = math.degrees(math.acos(np.clip((np.trace(a[:3, :3].T @ b[:3, :3]) - 1) / 2, -1, 1)))
        assert angle < 0.1
        assert np.abs(a[:3, 3] - b[:3, 3]).max() < 1e-3
        assert np.abs(got.mesh.vertices - want.mesh.vertices).max() < 1e-3


def test_kabsch_and_column_major():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(20, 3))
    m = np.eye(4)
    c, s = math.cos(0.7), math.sin(0.7)
    m[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    m[:3, 3] = [1, -2, 0.5]
    assert np.allclose(kabsch(pts, pts @ m[:3, :3].T + m[:3, 3]), m)
    assert np.allclose(np.array(column_major(m)).reshape(4, 4).T, m)
    assert column_major(m)[12:15] == [1.0, -2.0, 0.5]


def test_generated_scenes_round_trip(tmp_path):
    synthetic = pytest.importorskip("cgb.scenes.synthetic.generator")
    scenes = synthetic.generate_scenes(2, 3)
    write_root(tmp_path, scenes)
    got = load_root(tmp_path)
    assert [g.id for g in got] == [h.id for h in scenes]
    for h, g in zip(scenes, got, strict=True):
        for a, b in zip(h.scans, g.scans, strict=True):
            assert set(a.objects) == set(b.objects)
            r = a.to_standard[:3, :3].T @ b.to_standard[:3, :3]
            assert math.degrees(math.acos(np.clip((np.trace(r) - 1) / 2, -1, 1))) < 0.1
            for oid, o in a.objects.items():
                assert np.allclose(o.box.center, b.objects[oid].box.center, atol=1e-3)
                assert np.allclose(o.box.size, b.objects[oid].box.size, atol=1e-3)
        for r in h.rescans:
            assert g.annotated[r.id] == g.status(g.id, r.id) == h.status(h.id, r.id)
