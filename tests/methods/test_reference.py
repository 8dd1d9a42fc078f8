from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from cgb.env import GroundingEnv
from cgb.geometry import Intrinsics, iou_3d
from cgb.methods.reference import LookAroundLargest, NoOp, points_to_box
from cgb.perception.base import Perception
from tests.conftest import make_history

SRC = Path(__file__).resolve().parents[2] / "src" / "cgb" / "methods" / "reference.py"


class _EmptyMemory:
    poses: list = []

    def __len__(self) -> int:
        return 0


@pytest.fixture(scope="module")
def world():
    pytest.importorskip("moderngl")
    from cgb.perception.oracle.backend import OracleVLM
    from cgb.perception.oracle.vision import OracleDetector, OracleSegmenter
    from cgb.render import Renderer

    h = make_history()
    scan = h.reference
    labels = {scan.id: {i: o.category for i, o in scan.objects.items()}}
    perception = Perception(OracleVLM(labels), OracleDetector(labels), OracleSegmenter())
    renderer = Renderer(scan, Intrinsics.scannet().scaled(160, 120))
    yield scan, perception, renderer
    renderer.release()


def test_lookaround_boxes_the_largest_visible_instance(world):
    scan, perception, renderer = world
    env = GroundingEnv("the chair closest to the table", memory=_EmptyMemory(), renderer=renderer)
    pred = LookAroundLargest(perception).run(env)
    assert env.cost.actions == 18
    # First view pitched 20 deg down, then 17 steps of 20 deg (the pitch does not add up).
    assert env.cost.rot_s == pytest.approx(math.radians(20) + 17 * math.radians(20), rel=1e-6)
    assert env.cost.trans_s == pytest.approx(0.0, abs=1e-9)
    assert pred.box is not None and env.submitted.to_list() == pred.box.to_list()  # submit keeps a fresh copy
    chairs = [o for o in scan.objects.values() if o.category == "chair"]
    assert max(iou_3d(pred.box, c.box) for c in chairs) > 0.25
    assert pred.trace.vlm_calls >= 1
    assert [e["module"] for e in pred.trace.events] == ["query_analysis", "detection", "projection"]


def test_lookaround_without_target_answers_nothing(world):
    _, perception, renderer = world
    env = GroundingEnv("the piano closest to the table", memory=_EmptyMemory(), renderer=renderer)
    pred = LookAroundLargest(perception, views=3).run(env)
    assert pred.box is None and env.cost.actions == 3


def test_noop_costs_nothing(world):
    _, perception, renderer = world
    env = GroundingEnv("q", memory=_EmptyMemory(), renderer=renderer)
    assert NoOp(perception).run(env).box is None and env.cost.actions == 0


def test_points_to_box_needs_points():
    import numpy as np

    assert points_to_box(np.zeros((3, 3), np.float32), 10) is None
    b = points_to_box(np.random.default_rng(0).uniform(0, 1, (500, 3)), 10)
    assert b is not None and np.all(b.size > 0.8)


def test_reference_methods_never_read_truth():
    code = SRC.read_text()
    assert not re.search(r"\.truth\b", code.split('"""', 2)[2])
