from __future__ import annotations

import numpy as np
import pytest

from cgb.scenes import ChangeStatus, Mesh, ObjectInstance
from cgb.scenes.model import MOVE_TOLERANCE

V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [2, 2, 2]], np.float32)
F = np.array([[0, 1, 2], [1, 3, 2], [2, 3, 4]])
C = np.full((5, 3), 128, np.uint8)


def test_mesh_validation():
    Mesh(V, F, C)
    with pytest.raises(ValueError, match="out of range"):
        Mesh(V, [[0, 1, 5]], C)
    with pytest.raises(ValueError, match="no faces"):
        Mesh(V, np.zeros((0, 3)), C)
    with pytest.raises(ValueError, match="neither"):
        Mesh(V, F)
    with pytest.raises(ValueError, match="both"):
        Mesh(V, F, C, face_uv=np.zeros((3, 3, 2)))
    with pytest.raises(ValueError, match="vertex_object_ids"):
        Mesh(V, F, C, vertex_object_ids=[1, 2])
    with pytest.raises(ValueError, match="vertex_colors"):
        Mesh(V, F, C[:2])
    Mesh(V, F, face_uv=np.zeros((3, 3, 2)), texture=np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(ValueError, match="face_uv shape"):
        Mesh(V, F, face_uv=np.zeros((2, 3, 2)), texture=np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(ValueError, match="texture must be"):
        Mesh(V, F, face_uv=np.zeros((3, 3, 2)), texture=np.zeros((4, 4), np.uint8))


def test_face_object_ids_majority():
    m = Mesh(V, F, C, vertex_object_ids=[7, 7, 3, 3, 9])
    # [7,7,3] -> 7; [7,3,3] -> 3; [3,3,9] -> 3
    assert m.face_object_ids.tolist() == [7, 3, 3]
    m2 = Mesh(V, [[0, 2, 4]], C, vertex_object_ids=[1, 0, 2, 0, 3])  # all differ: first vertex
    assert m2.face_object_ids.tolist() == [1]
    assert Mesh(V, F, C).face_object_ids.tolist() == [0, 0, 0]


def test_mesh_transformed_and_bounds():
    m = Mesh(V, F, C, vertex_object_ids=[1, 1, 1, 1, 2])
    t = np.eye(4)
    t[:3, 3] = [1, 2, 3]
    moved = m.transformed(t)
    assert np.allclose(moved.vertices, V + [1, 2, 3])
    assert np.array_equal(moved.vertex_object_ids, m.vertex_object_ids)
    assert np.allclose(m.bounds.size, [2, 2, 2])


def test_object_box_and_structure():
    o = ObjectInstance(3, "chair", "chair", V[:4])
    assert np.allclose(o.box.center, [0.5, 0.5, 0]) and not o.is_structure
    assert ObjectInstance(1, "Wall", "wall", V).is_structure


def test_scan_and_status(history):
    ref, re1 = history.reference, history.rescans[0]
    assert ref.is_reference and not re1.is_reference
    assert history.scan("scene0_re1") is re1
    with pytest.raises(KeyError):
        history.scan("nope")
    assert set(ref.non_structure()) == {10, 11, 12, 13}
    st = history.status(ref.id, re1.id)
    assert st == {10: ChangeStatus.STATIC, 11: ChangeStatus.STATIC, 12: ChangeStatus.MOVED,
                  13: ChangeStatus.REMOVED, 14: ChangeStatus.ADDED}
    # Reverse direction swaps removed and added.
    back = history.status(re1.id, ref.id)
    assert back[13] == ChangeStatus.ADDED and back[14] == ChangeStatus.REMOVED
    assert history.status(ref.id, ref.id) == {i: ChangeStatus.STATIC for i in ref.non_structure()}
    assert MOVE_TOLERANCE > 0
