"""Geometry every module shares: poses, cameras, boxes and point clouds.

Conventions (stated once here): world = the standardized scene frame T_s (z up,
metres); poses are 4x4 camera-to-world with OpenCV camera axes (x right, y down,
z forward); pixel (u, v) integers are pixel centres.
"""

from __future__ import annotations

from cgb.geometry.boxes import Box3D, InvalidBox, OrientedBox, iou_3d, iou_oriented, scored_box
from cgb.geometry.camera import Intrinsics
from cgb.geometry.pointcloud import (
    random_downsample,
    statistical_outlier_mask,
    statistical_outlier_removal,
    uniform_downsample,
    voxel_downsample,
)
from cgb.geometry.pose import (
    Pose,
    PoseError,
    look_at,
    pose_from_yaw_pitch,
    rot_x,
    rot_y,
    rot_z,
    rotation_angle,
)

__all__ = [
    "Box3D",
    "Intrinsics",
    "InvalidBox",
    "OrientedBox",
    "Pose",
    "PoseError",
    "iou_3d",
    "iou_oriented",
    "look_at",
    "pose_from_yaw_pitch",
    "random_downsample",
    "rot_x",
    "rot_y",
    "rot_z",
    "rotation_angle",
    "scored_box",
    "statistical_outlier_mask",
    "statistical_outlier_removal",
    "uniform_downsample",
    "voxel_downsample",
]
