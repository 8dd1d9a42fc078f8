"""MCG's action policies as pose generators (paper appendix "Action Policy").

* OSS (Omnidirectional Scene Scanner): from pose p, 20 poses
  p . R_yaw(18 deg * i) . R_pitch(-20 deg), i = 0..19 - a full turn about the
  gravity axis, tilted down.
* SRAS (Spatial Relation Aware Scanner), from the anchor image's pose p^a with
  its roll removed (camera y down, x right):
  - up / down: back off 0.45 m along the optical axis, turn by -90, -45, 0, 45,
    90 deg about the gravity axis, and for each tilt by 0, 18, 36, 54 deg up
    (down: the same, tilted down) relative to p^a's pitch: 5 x 4 = 20 poses;
  - near / far / between: back off 0.15 m, move 20% of the way toward the room
    centre, 20 turns of 18 deg, each tilted 25 deg down.
* Ring (multi-view projection): 16 poses on a circle elevated 30 deg around a
  centre c at radius r = max(l / 2, 1.5 m) (the paper's rule, l = diagonal of
  the reference box), looking at c.

We turn about the world's gravity axis rather than the camera's local y so that
a pitched anchor pose never produces rolled views. Every position is then made
physically possible with ``FreeSpace`` (inside the room as remembered, not
inside remembered furniture) when one is given.
"""

from __future__ import annotations

import math

import numpy as np

from cgb.geometry import Pose, look_at, pose_from_yaw_pitch
from cgb.methods.space import FreeSpace
from cgb.perception.questions import Direction

OSS_STEPS = 20
OSS_YAW_DEG = 18.0
OSS_PITCH_DEG = -20.0
SRAS_VERTICAL_BACKOFF = 0.45
SRAS_VERTICAL_YAWS_DEG = (-90.0, -45.0, 0.0, 45.0, 90.0)
SRAS_VERTICAL_PITCHES_DEG = (0.0, 18.0, 36.0, 54.0)
SRAS_HORIZONTAL_BACKOFF = 0.15
SRAS_TOWARD_CENTRE = 0.2
SRAS_HORIZONTAL_PITCH_DEG = -25.0
RING_VIEWS = 16
RING_ELEVATION_DEG = 30.0
RING_MIN_RADIUS = 1.5


def _upright(pose: Pose) -> Pose:
    """The same position, heading and pitch without roll."""
    return pose_from_yaw_pitch(pose.position, pose.yaw, pose.pitch)


def _valid(poses: list[Pose], space: FreeSpace | None) -> list[Pose]:
    return poses if space is None else [space.valid_pose(p) for p in poses]


def oss_poses(pose: Pose, space: FreeSpace | None = None) -> list[Pose]:
    """OSS: 20 views at 18 deg yaw steps, pitched 20 deg down, from ``pose``'s position and heading."""
    yaw0 = pose.yaw
    pos = pose.position
    poses = [
        pose_from_yaw_pitch(pos, yaw0 + math.radians(OSS_YAW_DEG * i), math.radians(OSS_PITCH_DEG))
        for i in range(OSS_STEPS)
    ]
    return _valid(poses, space)


def sras_vertical_poses(anchor_pose: Pose, direction: Direction, space: FreeSpace | None = None) -> list[Pose]:
    """SRAS for 'up' / 'down': back off 0.45 m, 5 turns x 4 tilts (20 poses)."""
    if direction not in ("up", "down"):
        raise ValueError(f"sras_vertical_poses: direction must be 'up' or 'down', got {direction!r}")
    sign = 1.0 if direction == "up" else -1.0
    base = _upright(anchor_pose)
    back = base.translated_local((0.0, 0.0, -SRAS_VERTICAL_BACKOFF))
    if space is not None:
        back = space.valid_pose(back)
    pos, yaw0, pitch0 = back.position, base.yaw, base.pitch
    poses = []
    for dyaw in SRAS_VERTICAL_YAWS_DEG:
        for dpitch in SRAS_VERTICAL_PITCHES_DEG:
            pitch = float(np.clip(pitch0 + sign * math.radians(dpitch), -math.radians(85), math.radians(85)))
            poses.append(pose_from_yaw_pitch(pos, yaw0 + math.radians(dyaw), pitch))
    return poses


def sras_horizontal_poses(anchor_pose: Pose, room_centre: np.ndarray | None, space: FreeSpace | None = None) -> list[Pose]:
    """SRAS for near / far / between: back off 0.15 m, 20% toward the centre, 20 turns pitched -25 deg."""
    base = _upright(anchor_pose)
    pos = base.translated_local((0.0, 0.0, -SRAS_HORIZONTAL_BACKOFF)).position
    if room_centre is not None:
        c = np.asarray(room_centre, float)[:2]
        pos[:2] = pos[:2] + SRAS_TOWARD_CENTRE * (c - pos[:2])
    if space is not None:
        pos = space.make_valid(pos) if not space.is_free(pos[:2]) else pos
    return [
        pose_from_yaw_pitch(pos, base.yaw + math.radians(OSS_YAW_DEG * i), math.radians(SRAS_HORIZONTAL_PITCH_DEG))
        for i in range(OSS_STEPS)
    ]


def sras_poses(anchor_pose: Pose, direction: Direction, room_centre: np.ndarray | None, space: FreeSpace | None = None) -> list[Pose]:
    """SRAS poses for a parsed direction (up, down, near, far, between)."""
    if direction in ("up", "down"):
        return sras_vertical_poses(anchor_pose, direction, space)
    return sras_horizontal_poses(anchor_pose, room_centre, space)


def ring_radius(diagonal: float) -> float:
    """The paper's ring radius: max(l / 2, 1.5 m)."""
    return max(diagonal / 2.0, RING_MIN_RADIUS)


def ring_poses(
    centre: np.ndarray, diagonal: float, space: FreeSpace | None = None, *, views: int = RING_VIEWS,
    elevation_deg: float = RING_ELEVATION_DEG, min_radius: float = 0.6,
) -> list[Pose]:
    """Views on a 30-deg-elevated ring around ``centre`` looking at it.

    A ring position that is not free in ``space`` is pulled toward ``centre``
    (radius shrunk in 10% steps down to ``min_radius``); if none is free the
    view is dropped, so fewer than ``views`` poses may come back.
    """
    c = np.asarray(centre, float)
    r0 = ring_radius(diagonal)
    el = math.radians(elevation_deg)
    poses = []
    for i in range(views):
        th = 2 * math.pi * i / views
        direction = np.array([math.cos(th) * math.cos(el), math.sin(th) * math.cos(el), math.sin(el)])
        for scale in np.linspace(1.0, min_radius / r0 if r0 > min_radius else 1.0, 10):
            eye = c + r0 * scale * direction
            if space is None or space.is_free(eye[:2]):
                poses.append(look_at(eye, c))
                break
    return poses
