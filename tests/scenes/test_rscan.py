"""The 3RScan reader on a tiny root written by hand here (not by ``write_root``)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from cgb.geometry import Pose, pose_from_yaw_pitch
from cgb.geometry.pose import rot_z
from cgb.scenes import ChangeStatus, load_root
from cgb.scenes.rscan.reader import DatasetError, is_identity, load_sequence_frame, read_sequence

REF, RESCAN = "ref-0001", "rescan-0001"
# T_s -> reference native: turned 10 degrees, shifted.
STD_TO_REF = np.eye(4)
STD_TO_REF[:3, :3] = rot_z(math.radians(10))
STD_TO_REF[:3, 3] = [5.0, -3.0, 1.0]
# rescan -> reference (p_ref = M p_rescan): 90 degrees about z, then (1, 2, 0.5).
M = np.array([[0, -1, 0, 1], [1, 0, 0, 2], [0, 0, 1, 0.5], [0, 0, 0, 1]], float)
M_COLUMN_MAJOR = [0, 1, 0, 0, -1, 0, 0, 0, 0, 0, 1, 0, 1, 2, 0.5, 1]


def box_mesh(center, size, yaw: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    c, s = np.asarray(center, float), np.asarray(size, float) / 2
    bits = np.array([[(i >> k) & 1 for k in range(3)] for i in range(8)], float) * 2 - 1
    faces = [[0, 2, 3], [0, 3, 1], [4, 5, 7], [4, 7, 6], [0, 1, 5], [0, 5, 4],
             [2, 6, 7], [2, 7, 3], [0, 4, 6], [0, 6, 2], [1, 3, 7], [1, 7, 5]]
    return (bits * s) @ rot_z(yaw).T + c, np.array(faces)


def quad(corners) -> tuple[np.ndarray, np.ndarray]:
    return np.asarray(corners, float), np.array([[0, 1, 2], [0, 2, 3]])


def room(changed: bool) -> dict[int, tuple[str, np.ndarray, np.ndarray]]:
    """id -> (label, vertices (N, 3) in T_s, faces (M, 3) local)."""
    h = 2.5
    parts = {
        1: ("floor", *quad([[-2, -1.5, 0], [2, -1.5, 0], [2, 1.5, 0], [-2, 1.5, 0]])),
        2: ("wall", *quad([[-2, -1.5, 0], [-2, 1.5, 0], [-2, 1.5, h], [-2, -1.5, h]])),
        3: ("wall", *quad([[2, -1.5, 0], [2, 1.5, 0], [2, 1.5, h], [2, -1.5, h]])),
        4: ("wall", *quad([[-2, -1.5, 0], [2, -1.5, 0], [2, -1.5, h], [-2, -1.5, h]])),
        5: ("wall", *quad([[-2, 1.5, 0], [2, 1.5, 0], [2, 1.5, h], [-2, 1.5, h]])),
        7: ("table", *box_mesh([0.5, 0.3, 0.375], [1.2, 0.8, 0.75])),
    }
    if changed:
        parts[9] = ("chair", *box_mesh([-1.0, 0.8, 0.45], [0.5, 0.5, 0.9], 0.5))
        parts[12] = ("box", *box_mesh([1.5, -1.0, 0.2], [0.4, 0.4, 0.4]))
    else:
        parts[9] = ("chair", *box_mesh([-1.0, -0.5, 0.45], [0.5, 0.5, 0.9]))
        parts[11] = ("lamp", *box_mesh([1.5, 1.0, 0.75], [0.3, 0.3, 1.5]))
    return parts


def flatten(parts):
    verts, faces, ids, n = [], [], [], 0
    for oid, (_label, v, f) in sorted(parts.items()):
        verts.append(v)
        faces.append(f + n)
        ids.append(np.full(len(v), oid))
        n += len(v)
    return np.concatenate(verts), np.concatenate(faces), np.concatenate(ids)


def apply(m, p):
    return p @ m[:3, :3].T + m[:3, 3]


def write_ref(folder: Path) -> dict:
    parts = room(changed=False)
    v_std, faces, ids = flatten(parts)
    v = apply(STD_TO_REF, v_std)
    folder.mkdir(parents=True)
    # Textured OBJ: one vt per face corner, listed in reverse so vt indices differ from v indices.
    n_corner = 3 * len(faces)
    uv = np.stack([np.linspace(0, 1, n_corner), np.linspace(1, 0, n_corner)], axis=1)[::-1]
    lines = ["# hand-written", "mtllib mesh.refined.mtl"]
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in v]
    lines += [f"vt {a:.6f} {b:.6f}" for a, b in uv]
    lines.append("usemtl tex")
    for k, (a, b, c) in enumerate(faces):
        t = [n_corner - 3 * k, n_corner - 3 * k - 1, n_corner - 3 * k - 2]  # 1-based vt
        lines.append(f"f {a + 1}/{t[0]} {b + 1}/{t[1]} {c + 1}/{t[2]}")
    (folder / "mesh.refined.v2.obj").write_text("\n".join(lines) + "\n")
    (folder / "mesh.refined.mtl").write_text("newmtl tex\nKd 1 1 1\nmap_Kd mesh.refined_0.png\n")
    tex = np.arange(4 * 6 * 3, dtype=np.uint8).reshape(4, 6, 3) * 3
    Image.fromarray(tex).save(folder / "mesh.refined_0.png")
    # ASCII labels PLY.
    head = ["ply", "format ascii 1.0", f"element vertex {len(v)}"]
    head += [f"property float {k}" for k in "xyz"] + [f"property uchar {k}" for k in ("red", "green", "blue")]
    head += ["property ushort objectId", "property ushort globalId", "property uchar NYU40",
             "property uchar Eigen13", "property uchar RIO27", f"element face {len(faces)}",
             "property list uchar int vertex_indices", "end_header"]
    rows = [f"{x} {y} {z} 10 20 30 {i} {i + 100} 1 2 3" for (x, y, z), i in zip(v, ids, strict=True)]
    rows += [f"3 {a} {b} {c}" for a, b, c in faces]
    (folder / "labels.instances.annotated.v2.ply").write_text("\n".join(head + rows) + "\n")
    # semseg: the table's obb has its axes listed z first (row i = axis i), in native coordinates.
    r = STD_TO_REF[:3, :3]
    groups = []
    for oid, (label, _pv, _f) in sorted(parts.items()):
        g = {"id": oid, "objectId": oid, "label": label, "segments": [], "partId": oid}
        if oid == 7:
            axes = np.array([[0, 0, 1], r @ [1, 0, 0], r @ [0, 1, 0]])
            g["obb"] = {"centroid": apply(STD_TO_REF, np.array([[0.5, 0.3, 0.375]]))[0].tolist(),
                        "axesLengths": [0.75, 1.2, 0.8], "normalizedAxes": axes.reshape(-1).tolist()}
        groups.append(g)
    (folder / "semseg.v2.json").write_text(json.dumps({"scan_id": REF, "segGroups": groups}))
    return {"v": v, "faces": faces, "ids": ids, "uv": uv, "tex": tex, "parts": parts}


def write_rescan(folder: Path) -> dict:
    parts = room(changed=True)
    v_std, faces, ids = flatten(parts)
    v = apply(np.linalg.inv(M) @ STD_TO_REF, v_std)  # rescan native
    folder.mkdir(parents=True)
    lines = [f"v {x:.6f} {y:.6f} {z:.6f} 0.5 0.25 1.0" for x, y, z in v]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    (folder / "mesh.refined.v2.obj").write_text("\n".join(lines) + "\n")
    dt = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1"),
                   ("objectId", "<u2"), ("globalId", "<u2"), ("NYU40", "u1"), ("Eigen13", "u1"), ("RIO27", "u1")])
    table = np.zeros(len(v), dt)
    table["x"], table["y"], table["z"], table["objectId"] = v[:, 0], v[:, 1], v[:, 2], ids
    ft = np.zeros(len(faces), [("n", "u1"), ("i", "<i4", (3,))])
    ft["n"], ft["i"] = 3, faces
    head = ["ply", "format binary_little_endian 1.0", f"element vertex {len(v)}"]
    head += [f"property {'float' if dt[k].kind == 'f' else ('ushort' if dt[k].itemsize == 2 else 'uchar')} {k}"
             for k in dt.names]
    head += [f"element face {len(faces)}", "property list uchar int vertex_indices", "end_header"]
    (folder / "labels.instances.annotated.v2.ply").write_bytes(
        ("\n".join(head) + "\n").encode() + table.tobytes() + ft.tobytes())
    groups = [{"id": oid, "objectId": oid, "label": label} for oid, (label, _v, _f) in sorted(parts.items())]
    (folder / "semseg.v2.json").write_text(json.dumps({"scan_id": RESCAN, "segGroups": groups}))
    return {"v": v, "parts": parts}


def write_sequence(folder: Path, to_standard: np.ndarray) -> Pose:
    seq = folder / "sequence"
    seq.mkdir()
    k = "60 0 31.5 0 0 60 23.5 0 0 0 1 0 0 0 0 1"
    kd = "30 0 15.5 0 0 30 11.5 0 0 0 1 0 0 0 0 1"
    (seq / "_info.txt").write_text(
        f"m_versionNumber = 4\nm_colorWidth = 64\nm_colorHeight = 48\nm_depthWidth = 32\nm_depthHeight = 24\n"
        f"m_depthShift = 1000\nm_calibrationColorIntrinsic = {k}\nm_calibrationDepthIntrinsic = {kd}\n")
    start = pose_from_yaw_pitch([0, 0, 1.4], math.pi / 2)  # faces the y = 1.5 wall, 1.5 m away
    for i, pose in enumerate([start, start.yawed(0.2)]):
        native = np.linalg.inv(to_standard) @ pose.matrix
        (seq / f"frame-{i:06d}.pose.txt").write_text("\n".join(" ".join(f"{x:.9f}" for x in r) for r in native))
        rgb = np.zeros((48, 64, 3), np.uint8)
        rgb[:, :32] = [255, 0, 0]
        rgb[:, 32:] = [0, 0, 255]
        Image.fromarray(rgb).save(seq / f"frame-{i:06d}.color.jpg", quality=95)
        depth = np.full((24, 32), 1500, ">u2")
        depth[0, 0] = 0
        (seq / f"frame-{i:06d}.depth.pgm").write_bytes(b"P5\n32 24\n65535\n" + depth.tobytes())
    return start


def write_index(root: Path, rigid_chair=None, extra=None) -> None:
    chair_move = np.eye(4)
    chair_move[:3, 3] = [0.3, 0.2, 0]
    scene = {"reference": REF, "type": "test", "ambiguity": [], "scans": [{
        "reference": RESCAN, "transform": M_COLUMN_MAJOR, "removed": [11], "nonrigid": [],
        "rigid": [
            {"instance_reference": 7, "instance_rescan": 7, "symmetry": 0,
             "transform": np.eye(4).T.reshape(-1).tolist()},
            {"instance_reference": 9, "instance_rescan": 9, "symmetry": 0,
             "transform": rigid_chair or chair_move.T.reshape(-1).tolist()},
        ]}]}
    scene.update(extra or {})
    (root / "3RScan.json").write_text(json.dumps([scene]))
    objects = {"scans": [
        {"scan": REF, "objects": [{"id": "7", "global_id": "4", "label": "table",
                                   "attributes": {"color": ["brown"], "shape": ["rectangular"]}}]},
        {"scan": RESCAN, "objects": [{"id": "9", "label": "chair", "front_yaw": 0.25}]},
    ]}
    (root / "objects.json").write_text(json.dumps(objects))


@pytest.fixture
def root(tmp_path: Path) -> tuple[Path, dict, dict]:
    ref = write_ref(tmp_path / REF)
    res = write_rescan(tmp_path / RESCAN)
    write_index(tmp_path)
    return tmp_path, ref, res


def test_standardized_frame_and_transform_direction(root):
    path, ref, _ = root
    [scene] = load_root(path)
    t_ref = scene.reference.to_standard
    # T_s recovered: the inverse of the native frame the files were written in.
    assert np.allclose(t_ref, np.linalg.inv(STD_TO_REF), atol=1e-5)
    # Rescan: T_ref_std @ T_rescan2ref, read column-major.
    rescan = scene.rescans[0]
    assert np.allclose(rescan.to_standard, t_ref @ M, atol=1e-5)
    # Static geometry (walls, table) lands on the same T_s coordinates in both scans.
    for oid in (1, 2, 3, 4, 5, 7):
        a, b = scene.reference.objects[oid], rescan.objects[oid]
        assert np.allclose(a.vertices, b.vertices, atol=1e-4), oid
        assert np.allclose(a.vertices, room(False)[oid][1], atol=1e-4)
    room_box = scene.reference.room_bounds
    assert np.allclose(room_box.min, [-2, -1.5, 0], atol=1e-4) and np.allclose(room_box.max, [2, 1.5, 2.5], atol=1e-4)


def test_objects_ids_labels_obb_and_metadata(root):
    path, ref, _ = root
    [scene] = load_root(path)
    objs = scene.reference.objects
    assert set(objs) == {1, 2, 3, 4, 5, 7, 9, 11}
    assert objs[7].label == "table" and objs[11].label == "lamp" and objs[2].is_structure
    assert objs[7].global_id == 4 and objs[7].attributes == {"color": ["brown"], "shape": ["rectangular"]}
    assert np.allclose(objs[7].box.center, [0.5, 0.3, 0.375], atol=1e-4)
    assert np.allclose(objs[7].box.size, [1.2, 0.8, 0.75], atol=1e-4)
    # obb rows are axes: the vertical one (listed first) becomes the z extent.
    obb = objs[7].obb
    assert obb is not None and np.allclose(obb.size, [1.2, 0.8, 0.75]) and abs(obb.yaw) < 1e-6
    assert np.allclose(obb.center, [0.5, 0.3, 0.375], atol=1e-5)
    assert objs[9].obb is None
    # objectId mapping: per-vertex ids from the PLY, object vertices = mesh vertices with that id.
    mesh = scene.reference.mesh
    assert np.array_equal(mesh.vertex_object_ids, ref["ids"])
    assert np.allclose(objs[9].vertices, mesh.vertices[ref["ids"] == 9])
    assert set(mesh.face_object_ids.tolist()) == {1, 2, 3, 4, 5, 7, 9, 11}
    # front_yaw is stored in the scan's native frame: T_s adds the native->T_s rotation.
    re_yaw = math.atan2(scene.rescans[0].to_standard[1, 0], scene.rescans[0].to_standard[0, 0])
    assert scene.rescans[0].objects[9].front_yaw == pytest.approx(0.25 + re_yaw)


def test_texture_and_uv_path(root):
    path, ref, _ = root
    [scene] = load_root(path)
    mesh = scene.reference.mesh
    assert mesh.texture is not None and np.array_equal(mesh.texture, ref["tex"])
    assert mesh.vertex_colors is None
    n = 3 * len(ref["faces"])
    for k in (0, 5, len(ref["faces"]) - 1):
        want = ref["uv"][[n - 3 * k - 1, n - 3 * k - 2, n - 3 * k - 3]]
        assert np.allclose(mesh.face_uv[k], want, atol=1e-6)
    # The rescan has no texture: colours come from the OBJ's "v x y z r g b".
    rescan = scene.rescans[0].mesh
    assert rescan.texture is None and np.all(rescan.vertex_colors == [128, 64, 255])


def test_change_status_annotated_and_geometric_agree(root):
    path, _, _ = root
    [scene] = load_root(path)
    ann = scene.annotated[RESCAN]
    assert ann == {7: ChangeStatus.STATIC, 9: ChangeStatus.MOVED, 11: ChangeStatus.REMOVED, 12: ChangeStatus.ADDED}
    assert scene.status(REF, RESCAN) == ann


def test_identity_tolerance():
    m = np.eye(4)
    m[:3, 3] = [0.005, 0, 0]
    assert is_identity(m)
    m[:3, :3] = rot_z(math.radians(1.5))
    assert not is_identity(m)
    m[:3, :3] = np.eye(3)
    m[:3, 3] = [0.02, 0, 0]
    assert not is_identity(m)


def test_sequence_poses_and_frames(root):
    path, _, _ = root
    [scene] = load_root(path)
    start = write_sequence(path / REF, scene.reference.to_standard)
    seq = read_sequence(scene.reference)
    assert [i for i, _ in seq] == [0, 1]
    assert seq[0][1].allclose(start, atol=1e-6)
    assert seq[1][1].yaw == pytest.approx(start.yaw + 0.2)
    f = load_sequence_frame(scene.reference, 0)  # depth grid, colour sampled into it
    assert f.rgb.shape == (24, 32, 3) and f.depth[0, 0] == 0
    assert np.allclose(f.depth[f.depth > 0], 1.5)
    assert f.rgb[12, 5, 0] > 200 and f.rgb[12, 26, 2] > 200  # left red, right blue
    pts = f.intrinsics.backproject(f.depth, f.pose)
    assert np.allclose(pts[:, 1], 1.5, atol=1e-4)  # the y = 1.5 wall in T_s
    fc = load_sequence_frame(scene.reference, 1, resolution="color")
    assert fc.rgb.shape == (48, 64, 3) and 0 < (fc.depth > 0).mean() < 1
    assert np.allclose(fc.depth[fc.depth > 0], 1.5)


def test_damaged_sequence_images_name_the_file(root):
    path, _, _ = root
    [scene] = load_root(path)
    write_sequence(path / REF, scene.reference.to_standard)
    color = path / REF / "sequence" / "frame-000000.color.jpg"
    color.write_bytes(color.read_bytes()[:40])
    with pytest.raises(DatasetError, match=r"frame-000000.color.jpg: cannot read colour image"):
        load_sequence_frame(scene.reference, 0)
    depth = path / REF / "sequence" / "frame-000001.depth.pgm"
    depth.write_bytes(b"P5\n30000 30000\n65535\n" + b"\0" * 64)  # a header claiming 900 M pixels
    with pytest.raises(DatasetError, match=r"frame-000001.depth.pgm: depth image too large"):
        load_sequence_frame(scene.reference, 1)


def test_rigid_entry_including_scan_alignment_is_static(root):
    path, _, _ = root
    index = json.loads((path / "3RScan.json").read_text())
    # Table: reference -> rescan native, i.e. inv(M) for an object that did not move.
    index[0]["scans"][0]["rigid"][0]["transform"] = np.linalg.inv(M).T.reshape(-1).tolist()
    (path / "3RScan.json").write_text(json.dumps(index))
    [scene] = load_root(path)
    assert scene.annotated[RESCAN][7] == ChangeStatus.STATIC
    assert scene.annotated[RESCAN][9] == ChangeStatus.MOVED


def test_millimetre_translation_is_rescaled(root):
    path, _, _ = root
    index = json.loads((path / "3RScan.json").read_text())
    mm = M.copy()
    mm[:3, 3] *= 1000
    index[0]["scans"][0]["transform"] = mm.T.reshape(-1).tolist()
    (path / "3RScan.json").write_text(json.dumps(index))
    with pytest.warns(UserWarning, match="millimetres"):
        [scene] = load_root(path)
    assert np.allclose(scene.rescans[0].to_standard, scene.reference.to_standard @ M, atol=1e-5)


def test_missing_texture_falls_back_to_ply_colours_with_a_warning(root):
    path, _, _ = root
    (path / REF / "mesh.refined_0.png").unlink()
    with pytest.warns(UserWarning, match="no readable texture"):
        [scene] = load_root(path)
    mesh = scene.reference.mesh
    assert mesh.texture is None and np.all(mesh.vertex_colors == [10, 20, 30])
    (path / REF / "mesh.refined_0.png").write_bytes(b"not a png")
    with pytest.raises(DatasetError, match="cannot read texture"):
        load_root(path)
