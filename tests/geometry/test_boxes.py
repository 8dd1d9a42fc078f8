from __future__ import annotations

import math

import numpy as np
import pytest

from cgb.geometry import Box3D, OrientedBox, iou_3d, iou_oriented
from cgb.geometry.boxes import clip_convex, polygon_area


def test_box_basics():
    b = Box3D.from_points(np.array([[0, 0, 0], [2, 1, 3], [1, 0.5, 1]]))
    assert np.allclose(b.center, [1, 0.5, 1.5]) and np.allclose(b.size, [2, 1, 3])
    assert b.volume == pytest.approx(6)
    assert np.allclose(b.min, [0, 0, 0]) and np.allclose(b.max, [2, 1, 3])
    c = b.corners()
    assert c.shape == (8, 3) and np.allclose(c[0], b.min) and np.allclose(c[7], b.max)
    assert np.allclose(c[1], [2, 0, 0])  # bit 0 = x
    assert b.contains(np.array([[1, 0.5, 1], [3, 0, 0]])).tolist() == [True, False]
    assert b.contains(np.array([[2.05, 0, 0]]), margin=0.1).all()
    assert Box3D.from_list(b.to_list()).to_list() == b.to_list()
    with pytest.raises(ValueError):
        Box3D([0, 0, 0], [1, -1, 1])
    with pytest.raises(ValueError):
        Box3D([0, np.nan, 0], [1, 1, 1])
    with pytest.raises(ValueError):
        Box3D.from_points(np.zeros((0, 3)))


def test_iou_hand_computed():
    a = Box3D([0, 0, 0], [2, 2, 2])
    assert iou_3d(a, a) == pytest.approx(1.0)  # identical
    assert iou_3d(a, Box3D([5, 0, 0], [2, 2, 2])) == 0.0  # disjoint
    assert iou_3d(a, Box3D([2, 0, 0], [2, 2, 2])) == 0.0  # touching faces
    assert iou_3d(a, Box3D([0, 0, 0], [1, 1, 1])) == pytest.approx(1 / 8)  # nested
    # Partial: shifted by 1 along x -> intersection 1*2*2 = 4, union 8 + 8 - 4 = 12.
    assert iou_3d(a, Box3D([1, 0, 0], [2, 2, 2])) == pytest.approx(4 / 12)
    # Partial on two axes: intersection 1*1*2 = 2, union 14.
    b = Box3D([1, 1, 0], [2, 2, 2])
    assert iou_3d(a, b) == pytest.approx(2 / 14) == pytest.approx(iou_3d(b, a))
    # Degenerate boxes.
    assert iou_3d(Box3D([0, 0, 0], [0, 0, 0]), Box3D([0, 0, 0], [0, 0, 0])) == 0.0


def test_oriented_iou():
    a = OrientedBox([0, 0, 0], [2, 2, 2], 0.0)
    assert iou_oriented(a, a) == pytest.approx(1.0)
    # Rotating a square by 90 degrees changes nothing.
    assert iou_oriented(a, OrientedBox([0, 0, 0], [2, 2, 2], math.pi / 2)) == pytest.approx(1.0)
    # Same as axis-aligned IoU for yaw 0.
    b = OrientedBox([1, 0.5, 0.5], [2, 2, 2], 0.0)
    assert iou_oriented(a, b) == pytest.approx(iou_3d(a.aligned(), b.aligned()))
    # Square rotated 45 degrees inside the same square: octagon area = 8 (sqrt 2 - 1) for side 2.
    c = OrientedBox([0, 0, 0], [2, 2, 2], math.pi / 4)
    inter = 8 * (math.sqrt(2) - 1) * 2
    assert iou_oriented(a, c) == pytest.approx(inter / (16 - inter), rel=1e-6)
    assert iou_oriented(a, OrientedBox([10, 0, 0], [2, 2, 2], 0.3)) == 0.0
    # Enclosing aligned box of a rotated box.
    al = c.aligned()
    assert np.allclose(al.size[:2], [2 * math.sqrt(2)] * 2)


def test_polygon_helpers():
    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    assert polygon_area(sq) == pytest.approx(1.0)
    assert polygon_area(clip_convex(sq, sq + 0.5)) == pytest.approx(0.25)
    assert len(clip_convex(sq, sq + 5)) == 0
