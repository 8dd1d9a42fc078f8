"""CAG's memory pieces on constructed data: detection clusters, the 3D relation check, contact growth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cgb.frame import Frame
from cgb.geometry import Box3D, Intrinsics, look_at, pose_from_yaw_pitch
from cgb.methods.cag.box import extend_to_contact
from cgb.methods.cag.memory import box_point, cluster_detections, supported
from cgb.methods.cag.relation import plausible
from cgb.perception.detections import Detections2D

K = Intrinsics(64, 48, 50.0, 50.0, 31.5, 23.5)


def flat(pose, depth=2.0):
    return Frame(np.zeros((48, 64, 3), np.uint8), np.full((48, 64), depth, np.float32), pose, K)


def test_box_point_back_projects_the_box_centre_at_its_depth():
    f = flat(pose_from_yaw_pitch((0, 0, 1), math.pi / 2, 0.0))  # looking along +y
    p = box_point(f, np.array([27.5, 19.5, 35.5, 27.5]))  # centred on the principal point
    assert p == pytest.approx([0.0, 2.0, 1.0], abs=1e-6)


def test_clusters_join_views_of_one_object_and_keep_others_apart():
    target = np.array([0.0, 2.0, 1.0])
    frames, dets = [], []
    for i, a in enumerate((-20, 0, 20)):  # three views of one spot, plus a lone box elsewhere in one of them
        pose = look_at(target + 2.0 * np.array([math.sin(math.radians(a)), -math.cos(math.radians(a)), 0]), target)
        frames.append(flat(pose))
        boxes, labels = [[27.5, 19.5, 35.5, 27.5]], ["cup"]
        if i == 1:
            boxes.append([2.0, 2.0, 8.0, 8.0])
            labels.append("cup")
        dets.append(Detections2D(boxes, [0.9] * len(boxes), labels))
    clusters = cluster_detections(frames, dets, "cup")
    assert [c.support for c in clusters] == [3, 1]
    assert clusters[0].centre == pytest.approx(target, abs=0.05)
    assert [c.support for c in supported(clusters)] == [3]  # the lone box is noise
    assert cluster_detections(frames, dets, "table") == []


TABLE = np.array([[x, y, z] for x in (0.0, 1.0) for y in (0.0, 1.0) for z in (0.0, 0.75)])
CUP_ON = np.array([[x, y, z] for x in (0.4, 0.5) for y in (0.4, 0.5) for z in (0.76, 0.86)])
CUP_FLOOR = CUP_ON + np.array([2.0, 0.0, -0.76])
SHELF_ABOVE = np.array([[x, y, z] for x in (0.2, 0.8) for y in (0.2, 0.8) for z in (1.5, 1.6)])


@pytest.mark.parametrize("direction,target,anchors,others,expected", [
    ("up", CUP_ON, [TABLE], None, True),
    ("up", SHELF_ABOVE, [TABLE], None, True),
    ("up", CUP_FLOOR, [TABLE], None, False),  # beside the table, on the floor
    ("down", TABLE, [CUP_ON], None, True),  # the table supports the cup
    ("down", TABLE, [SHELF_ABOVE], None, True),
    ("down", CUP_FLOOR, [TABLE], None, False),  # on the floor beside it is not under it
    ("down", CUP_ON, [TABLE], None, False),
    ("near", CUP_ON, [TABLE], [np.array([3.0, 0.5, 0.8])], True),
    ("near", CUP_FLOOR, [TABLE], [np.array([0.5, 0.5, 0.8])], False),  # a look-alike sits on the table
    ("far", CUP_FLOOR, [TABLE], [np.array([0.5, 0.5, 0.8])], True),
    ("far", CUP_ON, [TABLE], [np.array([3.0, 0.5, 0.8])], False),
    ("near", CUP_ON, [TABLE], [], True),  # no rival: nothing to compare
    ("between", CUP_ON + [2.0, 0, 0], [TABLE, TABLE + [4.0, 0, 0]], None, True),
    ("between", CUP_ON + [2.0, 3.0, 0], [TABLE, TABLE + [4.0, 0, 0]], None, False),  # off to the side
    ("up", CUP_ON, [], None, True),  # no anchor cloud: cannot tell, so no objection
    ("sideways", CUP_FLOOR, [TABLE], None, True),
])
def test_relation_check(direction, target, anchors, others, expected):
    assert plausible(direction, target, anchors, others) is expected


def test_a_sheet_against_a_wall_grows_to_the_wall():
    """A picture 3 cm in front of a wall is seen as its front face only; the wall around it ends it."""
    pose = pose_from_yaw_pitch((0, 0, 1.5), math.pi / 2, 0.0)  # looking along +y at a wall at y = 2
    depth = np.full((48, 64), 2.0, np.float32)
    mask = np.zeros((48, 64), bool)
    mask[16:32, 20:44] = True
    depth[mask] = 1.97
    frame = Frame(np.zeros((48, 64, 3), np.uint8), depth, pose, K)
    pts = K.backproject(depth, pose, mask)
    sheet = Box3D.from_points(pts)
    assert sheet.size[1] < 0.005
    grown = extend_to_contact(sheet, frame, mask)
    assert grown.size[1] == pytest.approx(0.03, abs=0.003)
    assert grown.min[1] == pytest.approx(sheet.min[1], abs=1e-6)  # grown away from the camera only
    # a thick object is left alone
    thick = Box3D(sheet.center, [sheet.size[0], 0.2, sheet.size[2]])
    assert extend_to_contact(thick, frame, mask).size == pytest.approx(thick.size)
    # nothing within reach behind it (a free-standing sheet): unchanged
    far = Frame(frame.rgb, np.where(mask, 1.97, 3.0).astype(np.float32), pose, K)
    assert extend_to_contact(sheet, far, mask).size == pytest.approx(sheet.size)
