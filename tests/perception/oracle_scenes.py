"""Rendered box rooms for the oracle tests: two scans of one room, a chair moved."""

from __future__ import annotations

import math

import numpy as np

from cgb.frame import Frame
from cgb.geometry import Intrinsics, Pose, pose_from_yaw_pitch
from cgb.render import Renderer
from cgb.render.testing import BoxSpec, box_room

INTRINSICS = Intrinsics.scannet().scaled(160, 120)

GREY = (200, 200, 200)


def room_boxes(chair_far_x: float = 1.8) -> list[BoxSpec]:
    """A 6 x 6 m room: a table with a cup on it, a chair beside it, a chair farther away."""
    hx = hy = 3.0
    t = 0.1
    return [
        BoxSpec(1, "floor", (-hx - t, -hy - t, -t), (hx + t, hy + t, 0.0), (150, 120, 90)),
        BoxSpec(2, "wall", (-hx - t, -hy - t, 0.0), (-hx, hy + t, 2.6), GREY),
        BoxSpec(3, "wall", (hx, -hy - t, 0.0), (hx + t, hy + t, 2.6), GREY),
        BoxSpec(4, "wall", (-hx, -hy - t, 0.0), (hx, -hy, 2.6), GREY),
        BoxSpec(5, "wall", (-hx, hy, 0.0), (hx, hy + t, 2.6), GREY),
        BoxSpec(10, "table", (-0.5, 1.0, 0.0), (0.5, 1.8, 0.75), (120, 70, 30)),
        BoxSpec(11, "chair", (-1.0, 1.2, 0.0), (-0.6, 1.6, 0.9), (200, 40, 40)),
        BoxSpec(12, "chair", (chair_far_x, 1.2, 0.0), (chair_far_x + 0.4, 1.6, 0.9), (40, 40, 200)),
        BoxSpec(20, "cup", (0.0, 1.3, 0.75), (0.15, 1.45, 0.9), (240, 240, 40)),
        BoxSpec(21, "cup", (-2.2, 0.3, 0.0), (-2.05, 0.45, 0.15), (240, 240, 40)),
        BoxSpec(30, "sofa", (-1.0, -2.9, 0.0), (1.0, -2.1, 0.8), (90, 160, 90)),
    ]


#: scan id -> objectId -> category, as a benchmark's label map gives it.
LABELS = {
    scan: {b.oid: b.label for b in room_boxes()} for scan in ("scan-a", "scan-b")
}


def pose(x: float, y: float, yaw_deg: float, pitch_deg: float = -20.0, z: float = 1.4) -> Pose:
    return pose_from_yaw_pitch(np.array([x, y, z]), math.radians(yaw_deg), math.radians(pitch_deg))


#: Named views of the room.
VIEWS = {
    "all": pose(0.5, -1.6, 90),  # table, cup on it, both chairs
    "sofa": pose(0.0, 0.0, -90),  # the sofa, nothing else of interest
    "near_pair": pose(-0.8, -0.5, 90, -30),  # table and the near chair
    "far_chair": pose(2.0, -0.5, 90, -30),  # the far chair only
    "floor_cup": pose(-2.1, -0.8, 90, -45),  # the cup on the floor
}


class Rooms:
    """Renders views of scan-a (original) and scan-b (far chair moved 1 m towards the wall)."""

    def __init__(self) -> None:
        self._renderers = {
            "scan-a": Renderer(box_room(room_boxes(), scan_id="scan-a"), INTRINSICS),
            "scan-b": Renderer(box_room(room_boxes(chair_far_x=0.8 + 1.8), scan_id="scan-b"), INTRINSICS),
        }

    def frame(self, view: str, scan: str = "scan-a", frame_id: int = 0) -> Frame:
        return self._renderers[scan].render(VIEWS[view], frame_id=frame_id)

    def frames(self, views: list[str], scan: str = "scan-a") -> list[Frame]:
        return [self.frame(v, scan, i) for i, v in enumerate(views)]

    def release(self) -> None:
        for r in self._renderers.values():
            r.release()
