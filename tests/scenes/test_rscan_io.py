"""PLY and OBJ readers/writers on small hand-written files."""

from __future__ import annotations

import numpy as np
import pytest

from cgb.scenes.errors import DatasetError
from cgb.scenes.rscan.objio import read_mtl_texture, read_obj, write_obj
from cgb.scenes.rscan.plyio import read_ply, write_ply


def test_ply_binary_round_trip_and_big_endian(tmp_path):
    v = {"x": np.array([0, 1, 2], np.float32), "objectId": np.array([5, 0, 65535], np.uint16),
         "red": np.array([1, 2, 3], np.uint8)}
    write_ply(tmp_path / "a.ply", v, [[0, 1, 2]])
    p = read_ply(tmp_path / "a.ply")
    assert p.count == 3 and p.faces.tolist() == [[0, 1, 2]]
    assert p.vertex["objectId"].tolist() == [5, 0, 65535] and p.vertex["x"].dtype == np.float32
    # Big endian with a quad (fan triangulated) and an extra element after the faces.
    dt = np.dtype([("x", ">f4"), ("objectId", ">u2")])
    rows = np.array([(0.5, 1), (1.5, 2), (2.5, 3), (3.5, 4)], dt).tobytes()
    quad = np.array([4], ">u1").tobytes() + np.array([0, 1, 2, 3], ">i4").tobytes()
    head = (b"ply\nformat binary_big_endian 1.0\ncomment hi\nelement vertex 4\nproperty float x\n"
            b"property ushort objectId\nelement face 1\nproperty list uchar int vertex_indices\n"
            b"element extra 1\nproperty uchar q\nend_header\n")
    (tmp_path / "b.ply").write_bytes(head + rows + quad + b"\x07")
    p = read_ply(tmp_path / "b.ply")
    assert p.vertex["x"].tolist() == [0.5, 1.5, 2.5, 3.5] and p.vertex["objectId"].tolist() == [1, 2, 3, 4]
    assert p.faces.tolist() == [[0, 1, 2], [0, 2, 3]]


def test_ply_ascii_and_errors(tmp_path):
    head = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty ushort objectId\n" \
           "element face 2\nproperty list uchar int vertex_indices\nend_header\n"
    (tmp_path / "a.ply").write_text(head + "0 1\n1 2\n2 3\n3 0 1 2\n3 2 1 0\n")
    p = read_ply(tmp_path / "a.ply")
    assert p.vertex["objectId"].tolist() == [1, 2, 3] and p.faces.tolist() == [[0, 1, 2], [2, 1, 0]]
    (tmp_path / "b.ply").write_text(head + "0 1\n1 2\n2 3\n4 0 1 2 0\n3 2 1 0\n")
    assert read_ply(tmp_path / "b.ply").faces.tolist() == [[0, 1, 2], [0, 2, 0], [2, 1, 0]]
    (tmp_path / "c.ply").write_text(head + "0 1\n1 x\n2 3\n3 0 1 2\n3 2 1 0\n")
    with pytest.raises(DatasetError, match="vertex"):
        read_ply(tmp_path / "c.ply")
    (tmp_path / "d.ply").write_text(head + "0 1\n1 2\n")
    with pytest.raises(DatasetError, match="truncated"):
        read_ply(tmp_path / "d.ply")
    (tmp_path / "e.ply").write_text("not a ply")
    with pytest.raises(DatasetError, match="magic"):
        read_ply(tmp_path / "e.ply")
    (tmp_path / "f.ply").write_text(head.replace("ascii", "utf16"))
    with pytest.raises(DatasetError, match="format"):
        read_ply(tmp_path / "f.ply")
    with pytest.raises(DatasetError, match="cannot read"):
        read_ply(tmp_path / "missing.ply")


def test_obj_variants(tmp_path):
    (tmp_path / "a.obj").write_text(
        "# c\nmtllib m.mtl\nv 0 0 0 255 0 0\nv 1 0 0 0 255 0\nv 1 1 0 0 0 255\nv 0 1 0 9 9 9\n"
        "vn 0 0 1\nf 1//1 2//1 3//1\nf -4//1 -2//1 -1//1\n")
    o = read_obj(tmp_path / "a.obj")
    assert o.faces.tolist() == [[0, 1, 2], [0, 2, 3]] and o.face_uv is None and o.mtllib == "m.mtl"
    assert o.colors.tolist() == [[255, 0, 0], [0, 255, 0], [0, 0, 255], [9, 9, 9]]  # 0..255 kept
    (tmp_path / "b.obj").write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 1\nf 1/2/1 2/1/1 3/2/1 4/1/1\n")
    o = read_obj(tmp_path / "b.obj")
    assert o.faces.tolist() == [[0, 1, 2], [0, 2, 3]] and o.colors is None
    assert o.face_uv.tolist() == [[[1, 1], [0, 0], [1, 1]], [[1, 1], [1, 1], [0, 0]]]
    (tmp_path / "m.mtl").write_text("newmtl a\nmap_Kd -s 1 1 1 tex.png\n")
    assert read_mtl_texture(tmp_path / "m.mtl") == "tex.png"


@pytest.mark.parametrize("text,field", [
    ("f 1 2 3\n", "no vertices"), ("v 0 0 0\n", "no faces"), ("v 0 0\nf 1 1 1\n", "v"),
    ("v 0 0 0\nv 1 0 0\nf 1 2\n", "fewer than 3"), ("v 0 0 0\nv a 0 0\nf 1 2 1\n", "non-numeric"),
    ("v 0 0 0\nv 1 0 0\nvt 0 0\nf 1/1 2/1 1/1\nf 1 2 2\n", "some faces"),
])
def test_obj_errors(tmp_path, text, field):
    (tmp_path / "x.obj").write_text(text)
    with pytest.raises(DatasetError, match=field):
        read_obj(tmp_path / "x.obj")


def test_obj_write_read_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    v = rng.normal(size=(50, 3))
    f = rng.integers(0, 50, size=(80, 3))
    c = rng.integers(0, 256, size=(50, 3)).astype(np.uint8)
    write_obj(tmp_path / "c.obj", v, f, colors=c)
    o = read_obj(tmp_path / "c.obj")
    assert np.allclose(o.vertices, v, atol=1e-6) and np.array_equal(o.faces, f) and np.array_equal(o.colors, c)
    uv = rng.random((80, 3, 2)).astype(np.float32)
    write_obj(tmp_path / "t.obj", v, f, face_uv=uv, mtllib="m.mtl")
    o = read_obj(tmp_path / "t.obj")
    assert np.allclose(o.face_uv, uv, atol=1e-6) and o.mtllib == "m.mtl" and np.array_equal(o.faces, f)
