"""Shared test fixtures: a tiny changing room built in memory (no files, no generator)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cgb.geometry.pose import rot_z
from cgb.scenes.model import Mesh, ObjectInstance, Scan, SceneHistory


def box_mesh(center, size, yaw: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(8, 3) vertices and (12, 3) outward counter-clockwise faces of a box rotated about z."""
    c, s = np.asarray(center, float), np.asarray(size, float) / 2
    bits = np.array([[(i >> k) & 1 for k in range(3)] for i in range(8)], float) * 2 - 1
    v = (bits * s) @ rot_z(yaw).T + c
    faces = np.array([
        [0, 2, 3], [0, 3, 1], [4, 5, 7], [4, 7, 6],  # z- , z+
        [0, 1, 5], [0, 5, 4], [2, 6, 7], [2, 7, 3],  # y- , y+
        [0, 4, 6], [0, 6, 2], [1, 3, 7], [1, 7, 5],  # x- , x+
    ])
    return v, faces


def native_frame(yaw_deg: float, offset) -> np.ndarray:
    """(4, 4) to_standard for a native frame that is T_s turned by ``yaw_deg`` and shifted."""
    std_to_native = np.eye(4)
    std_to_native[:3, :3] = rot_z(math.radians(yaw_deg))
    std_to_native[:3, 3] = offset
    return np.linalg.inv(std_to_native)


# id -> (label, centre, size, yaw); ids 1..5 structure, then furniture.
ROOM = {
    1: ("floor", (0, 0, -0.05), (4.2, 3.2, 0.1), 0.0),
    2: ("wall", (-2.05, 0, 1.25), (0.1, 3.2, 2.5), 0.0),
    3: ("wall", (2.05, 0, 1.25), (0.1, 3.2, 2.5), 0.0),
    4: ("wall", (0, -1.55, 1.25), (4.0, 0.1, 2.5), 0.0),
    5: ("wall", (0, 1.55, 1.25), (4.0, 0.1, 2.5), 0.0),
    10: ("table", (0.0, 0.0, 0.375), (1.2, 0.8, 0.75), 0.0),
    11: ("chair", (-1.0, 0.3, 0.45), (0.45, 0.45, 0.9), 0.3),
    12: ("chair", (1.0, -0.4, 0.45), (0.45, 0.45, 0.9), -0.2),
    13: ("lamp", (1.6, 1.1, 0.8), (0.3, 0.3, 1.6), 0.0),
}


def build_scan(scan_id: str, scene_id: str, objects: dict, to_standard: np.ndarray) -> Scan:
    """A Scan in T_s from ``{id: (label, centre, size, yaw)}`` boxes."""
    verts, faces, ids, cols = [], [], [], []
    n = 0
    for oid, (_label, c, s, yaw) in sorted(objects.items()):
        v, f = box_mesh(c, s, yaw)
        verts.append(v)
        faces.append(f + n)
        ids.append(np.full(len(v), oid))
        cols.append(np.tile([(37 * oid) % 256, (91 * oid) % 256, (53 * oid) % 256], (len(v), 1)))
        n += len(v)
    v = np.concatenate(verts).astype(np.float32)
    mesh = Mesh(v, np.concatenate(faces), np.concatenate(cols), np.concatenate(ids))
    objs = {}
    for oid, (label, _c, _s, yaw) in objects.items():
        objs[oid] = ObjectInstance(oid, label, label, v[mesh.vertex_object_ids == oid],
                                   front_yaw=yaw if label == "chair" else None,
                                   attributes={"color": ["red"]} if oid == 10 else {})
    return Scan(scan_id, scene_id, mesh, objs, to_standard)


def make_history(ref_yaw: float = 25.0, rescan_yaw: float = -33.0) -> SceneHistory:
    """Reference + one rescan: chair 12 moved and turned, lamp 13 removed, box 14 added."""
    ref = build_scan("scene0_ref", "scene0_ref", ROOM, native_frame(ref_yaw, (3.0, -1.0, 0.7)))
    changed = dict(ROOM)
    changed[12] = ("chair", (0.6, -1.0, 0.45), (0.45, 0.45, 0.9), 0.9)
    del changed[13]
    changed[14] = ("box", (-1.5, -1.1, 0.2), (0.4, 0.3, 0.4), 0.0)
    rescan = build_scan("scene0_re1", "scene0_ref", changed, native_frame(rescan_yaw, (-2.0, 0.5, 1.2)))
    return SceneHistory(ref, [rescan])


@pytest.fixture
def history() -> SceneHistory:
    return make_history()


@pytest.fixture
def history_factory():
    """``make_history(ref_yaw, rescan_yaw)``: the same room seen from other native frames."""
    return make_history
