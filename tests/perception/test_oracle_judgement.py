"""The oracle's own relation rules on constructed, rendered views.

Some views are built so that the 3D rule (all of each object's points, as the
benchmark generator sees them) and the image evidence disagree: the oracle
must follow the image.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cgb.frame import Frame
from cgb.geometry import Intrinsics, pose_from_yaw_pitch
from cgb.perception import questions as q
from cgb.perception.oracle import OracleVLM, Views, frame_evidence, judge, shown_scale
from cgb.perception.oracle.judgement import surface_distance
from cgb.render import Renderer
from cgb.render.testing import BoxSpec, box_room
from tests.perception.oracle_scenes import room_boxes

INTRINSICS = Intrinsics.scannet().scaled(320, 240)

GREY = (200, 200, 200)


def shell() -> list[BoxSpec]:
    return [b for b in room_boxes() if b.label in ("floor", "wall")]


def pose(x, y, yaw, pitch=-20.0, z=1.4):
    return pose_from_yaw_pitch(np.array([x, y, z]), math.radians(yaw), math.radians(pitch))


class Room:
    def __init__(self, boxes: list[BoxSpec], scan: str = "j") -> None:
        self.boxes = shell() + boxes
        self.labels = {scan: {b.oid: b.label for b in self.boxes}}
        self.renderer = Renderer(box_room(self.boxes, scan_id=scan), INTRINSICS)

    def frames(self, *poses):
        return [self.renderer.render(p, frame_id=i) for i, p in enumerate(poses)]

    def box(self, oid: int) -> BoxSpec:
        return next(b for b in self.boxes if b.oid == oid)


def box_points(b: BoxSpec, n: int = 12) -> np.ndarray:
    """Points filling a box (the 3D view of the benchmark generator)."""
    g = [np.linspace(lo, hi, n) for lo, hi in zip(b.lo, b.hi, strict=True)]
    return np.stack(np.meshgrid(*g, indexing="ij"), -1).reshape(-1, 3)


# -- a nearer box hidden behind the anchor ------------------------------------------
HIDDEN = [
    BoxSpec(40, "cabinet", (-0.4, 1.0, 0.0), (0.4, 1.4, 1.8), (120, 80, 40)),
    BoxSpec(41, "box", (-0.2, 1.45, 0.0), (0.2, 1.75, 0.4), (230, 60, 60)),  # 5 cm behind it
    BoxSpec(42, "box", (0.75, 1.0, 0.0), (1.05, 1.3, 0.4), (60, 60, 230)),  # 35 cm beside it
]
FRONT = pose(0.3, -1.5, 90, -15, 1.2)  # the cabinet hides box 41
BACK = pose(0.4, 2.9, -90, -35, 1.6)  # both boxes in front of the cabinet


@pytest.fixture(scope="module")
def hidden():
    r = Room(HIDDEN)
    yield r
    r.renderer.release()


def test_the_hidden_nearer_object_is_not_chosen(hidden):
    front, back = hidden.frames(FRONT, BACK)
    assert 41 not in frame_evidence(front).seen and {41, 42} <= set(frame_evidence(back).seen)
    # The generator's 3D rule: box 41 is the nearer one.
    cab = box_points(hidden.box(40))
    assert surface_distance(box_points(hidden.box(41)), cab) < surface_distance(box_points(hidden.box(42)), cab)
    vlm = OracleVLM(hidden.labels)
    query = "the box closest to the cabinet"
    ask = lambda frames: vlm.ask(q.ImageSelection(  # noqa: E731
        images=frames, image_ids=list(range(len(frames))), query=query, target_class="box",
        anchor_classes=["cabinet"]))
    only_front = judge(Views([front], hidden.labels), "closest", "box", ["cabinet"])
    assert only_front.found and only_front.view.seen.obj_id == 42 and only_front.margin_m is None
    assert ask([front]).found
    both = judge(Views([front, back], hidden.labels), "closest", "box", ["cabinet"])
    assert both.view.frame == 1 and both.view.seen.obj_id == 41
    assert both.margin_m == pytest.approx(0.30, abs=0.08)  # 0.35 m vs 0.05 m, from the visible surfaces
    assert ask([front, back]).image_id == 1
    far = judge(Views([front, back], hidden.labels), "farthest", "box", ["cabinet"])
    assert far.view.seen.obj_id == 42


# -- vertical order and support --------------------------------------------------------------
VERTICAL = [
    BoxSpec(50, "table", (-0.5, 1.0, 0.70), (0.5, 1.8, 0.75), (120, 70, 30)),  # a table top
    BoxSpec(51, "cup", (-0.1, 1.3, 0.75), (0.05, 1.45, 0.9), (240, 240, 40)),  # on the table
    BoxSpec(52, "cup", (1.2, 1.3, 0.0), (1.35, 1.45, 0.15), (240, 240, 40)),  # on the floor
    BoxSpec(53, "lamp", (-0.15, 1.25, 1.6), (0.15, 1.55, 1.9), (250, 250, 200)),  # hanging above the table
    BoxSpec(54, "lamp", (-1.6, 1.3, 0.0), (-1.4, 1.5, 1.2), (250, 250, 200)),  # on the floor, beside it
    BoxSpec(55, "box", (-0.2, 1.2, 0.0), (0.2, 1.6, 0.3), (60, 160, 60)),  # under the table
    BoxSpec(56, "box", (1.5, 0.4, 0.0), (1.8, 0.7, 0.3), (60, 160, 60)),
    BoxSpec(57, "picture", (-0.4, 2.98, 1.3), (0.4, 3.0, 1.8), (30, 30, 160)),  # far wall, not above
    BoxSpec(58, "book", (0.2, 1.2, 0.75), (0.4, 1.5, 0.8), (200, 30, 120)),  # on the table
]
SIDE = pose(0.1, -2.5, 90, -5, 1.0)


@pytest.fixture(scope="module")
def vertical():
    r = Room(VERTICAL)
    yield r
    r.renderer.release()


@pytest.mark.parametrize(
    ("relation", "target", "anchor", "winner"),
    [
        ("supported_by", "cup", "table", 51),
        ("above", "lamp", "table", 53),
        ("below", "box", "table", 55),
        ("supporting", "table", "book", 50),
        ("closest", "cup", "table", 51),
        ("farthest", "box", "table", 56),
    ],
)
def test_vertical_and_support_rules(vertical, relation, target, anchor, winner):
    (frame,) = vertical.frames(SIDE)
    c = judge(Views([frame], vertical.labels), relation, target, [anchor])
    assert c.found and c.view.seen.obj_id == winner, (relation, c.reason)


def test_image_plane_order_is_not_enough_for_above(vertical):
    # The picture on the far wall appears above the table in the image but is not over it.
    (frame,) = vertical.frames(SIDE)
    fe = frame_evidence(frame)
    assert fe.seen[57].centre[1] < fe.seen[50].centre[1]  # higher in the image
    c = judge(Views([frame], vertical.labels), "above", "picture", ["table"])
    assert not c.found and c.view.seen.obj_id == 57


def test_support_needs_contact_in_the_image(vertical):
    (frame,) = vertical.frames(SIDE)
    c = judge(Views([frame], vertical.labels), "supported_by", "lamp", ["table"])
    assert not c.found  # the hanging lamp is above the table, not on it


# -- between ------------------------------------------------------------------------------------
BETWEEN = [
    BoxSpec(60, "bed", (-2.2, 1.0, 0.0), (-1.2, 2.0, 0.5), (200, 200, 250)),
    BoxSpec(61, "desk", (1.2, 1.0, 0.0), (2.2, 2.0, 0.75), (120, 70, 30)),
    BoxSpec(62, "chair", (-0.2, 1.3, 0.0), (0.2, 1.7, 0.9), (200, 40, 40)),
    BoxSpec(63, "chair", (-0.2, -0.6, 0.0), (0.2, -0.2, 0.9), (200, 40, 40)),
]


def test_between_the_two_anchors():
    r = Room(BETWEEN)
    try:
        (frame,) = r.frames(pose(0.0, -2.6, 90, -20, 1.6))
        assert {60, 61, 62, 63} <= set(frame_evidence(frame).seen)
        c = judge(Views([frame], r.labels), "between", "chair", ["bed", "desk"])
        assert c.found and c.view.seen.obj_id == 62 and c.margin_m is not None and c.margin_m > 0.3
        vlm = OracleVLM(r.labels)
        ans = vlm.ask(q.ImageSelection(images=[frame], image_ids=[7], query="the chair between the bed and the desk",
                                       target_class="chair", anchor_classes=["bed", "desk"]))
        assert ans.found and ans.image_id == 7 and "centre" in ans.description
    finally:
        r.renderer.release()


# -- what a thumbnail shows -------------------------------------------------------------------------
def test_shown_scale_follows_the_stitched_grid_and_detail():
    full = (968, 1296)
    assert shown_scale(full, 1) == pytest.approx(768 / 968)  # high detail: shorter side to 768
    assert shown_scale(full, 24) == pytest.approx(2048 / (4 * 968))  # 4 x 1 grid, longer side 2048
    assert shown_scale(full, 160) == pytest.approx(0.197, abs=0.002)  # 9 x 3 grid, then 768 px
    assert shown_scale(full, 1, "low") == pytest.approx(512 / 1296)
    assert shown_scale((242, 324), 1) == 1.0  # small frames are never enlarged


def test_small_objects_vanish_in_many_stitched_views():
    truth = np.ones((968, 1296), np.int32)
    truth[400:420, 600:620] = 8  # a 20 x 20 px cup
    frame = Frame(np.full((968, 1296, 3), 128, np.uint8), np.full((968, 1296), 2.0, np.float32),
                  pose(0, 0, 90, 0), Intrinsics.scannet(), truth, 0, "s")
    labels = {"s": {1: "floor", 8: "cup"}}
    assert Views([frame], labels).of_class(0, "cup")
    assert Views([frame], labels, detail="low").of_class(0, "cup")
    assert not Views([frame] * 160, labels).of_class(0, "cup")
    assert not Views([frame] * 24, labels, detail="low").of_class(0, "cup")
