"""Change status from 3RScan.json's annotations, not box geometry, on a root written by hand here.

The rescan of the fixture disagrees with geometry both ways, as real rescans do:
the table was reconstructed 10 cm off (a partial scan) but nobody moved it
(not in ``rigid``: static), and chair 8 was annotated as moved by 3 cm, which its
box does not show beyond the 5 cm geometric tolerance.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from cgb.scenes import ChangeStatus, load_root
from tests.scenes.test_rscan import box_mesh, flatten, quad

REF, RESCAN = "dis-ref", "dis-r1"
NATIVE = np.eye(4)
NATIVE[:3, 3] = [3.0, -1.0, 0.5]  # T_s -> native of both scans (the rescan transform is the identity)


def parts(rescan: bool) -> dict:
    h = 2.5
    table_x = 0.10 if rescan else 0.0  # a reconstruction difference, not a move
    chair8_x = 0.93 if rescan else 0.90  # a small annotated move
    return {
        1: ("floor", *quad([[-2, -1.5, 0], [2, -1.5, 0], [2, 1.5, 0], [-2, 1.5, 0]])),
        2: ("wall", *quad([[-2, -1.5, 0], [-2, 1.5, 0], [-2, 1.5, h], [-2, -1.5, h]])),
        3: ("wall", *quad([[2, 1.5, 0], [2, -1.5, 0], [2, -1.5, h], [2, 1.5, h]])),
        4: ("wall", *quad([[2, -1.5, 0], [-2, -1.5, 0], [-2, -1.5, h], [2, -1.5, h]])),
        5: ("wall", *quad([[-2, 1.5, 0], [2, 1.5, 0], [2, 1.5, h], [-2, 1.5, h]])),
        7: ("table", *box_mesh([table_x, 0.0, 0.375], [1.2, 0.8, 0.75])),
        8: ("chair", *box_mesh([chair8_x, 0.0, 0.45], [0.5, 0.5, 0.9])),
        9: ("chair", *box_mesh([-1.4, 0.6, 0.45], [0.5, 0.5, 0.9])),
        10: ("lamp", *box_mesh([1.5, 1.0, 0.75], [0.3, 0.3, 1.5])),
    }


def write_scan(folder: Path, scan_id: str, p: dict) -> None:
    v, faces, ids = flatten(p)
    v = v @ NATIVE[:3, :3].T + NATIVE[:3, 3]
    folder.mkdir(parents=True)
    colours = {1: "0.6 0.5 0.4", 7: "0.5 0.3 0.1", 8: "0.2 0.3 0.8", 9: "0.8 0.2 0.2", 10: "0.9 0.9 0.3"}
    lines = [f"v {x:.6f} {y:.6f} {z:.6f} {colours.get(int(i), '0.85 0.85 0.8')}"
             for (x, y, z), i in zip(v, ids, strict=True)]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    (folder / "mesh.refined.v2.obj").write_text("\n".join(lines) + "\n")
    head = ["ply", "format ascii 1.0", f"element vertex {len(v)}"]
    head += [f"property float {k}" for k in "xyz"] + [f"property uchar {k}" for k in ("red", "green", "blue")]
    head += ["property ushort objectId", "property ushort globalId", "property uchar NYU40",
             "property uchar Eigen13", "property uchar RIO27", f"element face {len(faces)}",
             "property list uchar int vertex_indices", "end_header"]
    rows = [f"{x} {y} {z} 10 20 30 {i} 0 0 0 0" for (x, y, z), i in zip(v, ids, strict=True)]
    rows += [f"3 {a} {b} {c}" for a, b, c in faces]
    (folder / "labels.instances.annotated.v2.ply").write_text("\n".join(head + rows) + "\n")
    groups = [{"id": oid, "objectId": oid, "label": label} for oid, (label, _v, _f) in sorted(p.items())]
    (folder / "semseg.v2.json").write_text(json.dumps({"scan_id": scan_id, "segGroups": groups}))


@pytest.fixture
def root(tmp_path: Path) -> Path:
    write_scan(tmp_path / REF, REF, parts(False))
    write_scan(tmp_path / RESCAN, RESCAN, parts(True))
    move = np.eye(4)
    move[:3, 3] = [0.03, 0.0, 0.0]  # in the reference's native frame
    scene = {"reference": REF, "type": "validation", "ambiguity": [], "scans": [{
        "reference": RESCAN, "transform": np.eye(4).T.reshape(-1).tolist(), "removed": [], "nonrigid": [],
        "rigid": [{"instance_reference": 8, "instance_rescan": 8, "symmetry": 0,
                   "transform": move.T.reshape(-1).tolist()},
                  {"instance_reference": 9, "instance_rescan": 9, "symmetry": 0,  # listed, not moved
                   "transform": np.eye(4).T.reshape(-1).tolist()}]}]}
    (tmp_path / "3RScan.json").write_text(json.dumps([scene]))
    (tmp_path / "objects.json").write_text(json.dumps({"scans": []}))
    return tmp_path


def test_annotations_decide_and_geometry_disagrees_both_ways(root):
    [scene] = load_root(root)
    ann = scene.status(RESCAN, REF)
    geo = scene.status(RESCAN, REF, "geometric")
    assert ann[7] == ChangeStatus.STATIC and geo[7] == ChangeStatus.MOVED  # reconstructed off, not moved
    assert ann[8] == ChangeStatus.MOVED and geo[8] == ChangeStatus.STATIC  # moved 3 cm, as annotated
    assert ann[9] == geo[9] == ChangeStatus.STATIC  # a rigid entry with the identity is static
    assert ann[10] == geo[10] == ChangeStatus.STATIC
    assert sorted((o, a.value, g.value) for o, a, g in scene.status_disagreements(RESCAN, REF)) == [
        (7, "static", "moved"), (8, "moved", "static")]
    # Either direction of the pair reads the same annotations.
    assert scene.status(REF, RESCAN) == ann
    assert set(scene.motions[RESCAN]) == {8}
    assert np.allclose(scene.motions[RESCAN][8][:3, 3], [0.03, 0, 0], atol=1e-6)
    with pytest.raises(ValueError, match="change-status source"):
        scene.status(RESCAN, REF, "boxes")


def test_hand_made_scene_without_annotations_falls_back_to_geometry(root):
    [scene] = load_root(root)
    scene.annotated.clear()
    assert not scene.has_annotations(RESCAN, REF)
    assert scene.status(RESCAN, REF) == scene.status(RESCAN, REF, "geometric")
    assert scene.status_disagreements(RESCAN, REF) == []


@pytest.mark.parametrize("source", ["annotated", "geometric"])
def test_build_follows_the_change_status_source(root, tmp_path, source):
    from cgb.benchmark.build import build_benchmark
    from cgb.benchmark.samples import read_samples
    from cgb.geometry import Intrinsics

    out = tmp_path / f"bench-{source}"
    m = build_benchmark(root, out, n_samples=2, per_relation={"closest": 1, "farthest": 1}, seed=0,
                        intrinsics=Intrinsics.scannet().scaled(64, 48), progress=False, change_status=source)
    samples = {s.target_id: s for s in read_samples(out / "samples.jsonl")}
    assert set(samples) == {8, 9}
    want_target = {"annotated": "moved", "geometric": "static"}[source]
    want_anchor = {"annotated": "static", "geometric": "moved"}[source]
    assert samples[8].target_status == want_target
    for s in samples.values():
        assert all(st == want_anchor for a, st in zip(s.anchor_ids, s.anchor_status, strict=True) if a == 7)
    with open(out / "descriptions.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["scan_id"] == REF]
    assert {r["target_status"] for r in rows if r["target_id"] == "8"} == {want_target}
    assert {r["anchor_status"] for r in rows if r["anchor_ids"] == "[7]"} == {f"['{want_anchor}']"}
    assert m.config["change_status"] == source and m.config["realism"] == "real"
    assert json.loads((out / "build.json").read_text())["config"]["change_status"] == source
    dis = m.diagnostics["status_disagreements"][RESCAN]
    assert dis["static_but_geometry_moved"] == [7] and dis["moved_but_geometry_static"] == [8]
