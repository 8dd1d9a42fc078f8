"""Hand-built object layouts for the benchmark tests (box-shaped vertex sets)."""

from __future__ import annotations

import numpy as np

from cgb.geometry import Box3D
from cgb.scenes.categories import category_of
from cgb.scenes.model import Mesh, ObjectInstance, Scan, SceneHistory


def box_points(lo, hi, n: int = 9) -> np.ndarray:
    """(M, 3) float32 points on the surface of the box [lo, hi] (a grid per face)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    t = np.linspace(0, 1, n)
    g = np.stack(np.meshgrid(t, t, t, indexing="ij"), -1).reshape(-1, 3)
    g = g[np.any((g == 0) | (g == 1), axis=1)]
    return (lo + g * (hi - lo)).astype(np.float32)


def obj(oid: int, label: str, lo, hi) -> ObjectInstance:
    return ObjectInstance(oid, label, category_of(label), box_points(lo, hi))


def box(lo, hi) -> Box3D:
    return Box3D.from_min_max(lo, hi)


def make_scan(scan_id: str, scene_id: str, objects: list[ObjectInstance]) -> Scan:
    """A scan whose mesh is a token triangle over the objects' points (enough for the benchmark logic)."""
    pts = np.concatenate([o.vertices for o in objects]) if objects else np.zeros((3, 3), np.float32)
    ids = np.concatenate([np.full(len(o.vertices), o.id) for o in objects]) if objects else np.zeros(3)
    mesh = Mesh(pts, np.array([[0, 1, 2]]), np.full((len(pts), 3), 128, np.uint8), ids.astype(np.int32))
    return Scan(scan_id, scene_id, mesh, {o.id: o for o in objects})


def living_room(scan_id: str = "scanA", scene_id: str | None = None, shift_chair: float = 0.0) -> Scan:
    """Table with a lamp on it, three chairs around, a plant between sofa and cabinet, a wall."""
    objs = [
        obj(1, "table", [0, 0, 0], [1, 1, 0.75]),
        obj(2, "lamp", [0.4, 0.4, 0.76], [0.6, 0.6, 1.2]),
        obj(3, "chair", [1.3 + shift_chair, 0, 0], [1.8 + shift_chair, 0.5, 0.9]),  # 0.3 m from the table
        obj(4, "chair", [2.5, 0, 0], [3.0, 0.5, 0.9]),  # 1.5 m
        obj(5, "chair", [4.0, 0, 0], [4.5, 0.5, 0.9]),  # 3.0 m
        obj(6, "sofa", [-2, 3, 0], [-1, 4, 0.8]),
        obj(7, "cabinet", [1, 3, 0], [2, 4, 1.0]),
        obj(8, "plant", [-0.25, 3.25, 0], [0.25, 3.75, 0.6]),
        obj(9, "plant", [-0.25, -3.0, 0], [0.25, -2.5, 0.6]),
        obj(10, "wall", [-5, 5, 0], [5, 5.1, 2.5]),
    ]
    return make_scan(scan_id, scene_id or scan_id, objs)


def scene_of(reference: Scan, *rescans: Scan) -> SceneHistory:
    return SceneHistory(reference, list(rescans))
