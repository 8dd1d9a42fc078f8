from __future__ import annotations

import numpy as np
import pytest
from tests.benchmark.bench_layouts import box, box_points

from cgb.benchmark import relations as R

TABLE = box([0, 0, 0], [1.0, 1.0, 0.75])


def test_min_distance_is_point_to_point():
    a = box_points([0, 0, 0], [1, 1, 1])
    b = box_points([1.5, 0, 0], [2, 1, 1])
    assert R.min_distance(a, b) == pytest.approx(0.5, abs=1e-6)
    with pytest.raises(ValueError):
        R.min_distance(a, np.zeros((0, 3)))


@pytest.mark.parametrize(
    "dists,mode,expected",
    [
        ({1: 0.5, 2: 0.71}, "closest", 1),   # wins by 0.21 > 0.2
        ({1: 0.5, 2: 0.69}, "closest", None),  # margin 0.19: too close to call
        ({1: 0.5, 2: 0.6, 3: 1.0}, "farthest", 3),
        ({1: 0.5, 2: 0.85, 3: 1.0}, "farthest", None),
        ({7: 2.0}, "closest", 7),
        ({}, "farthest", None),
    ],
)
def test_choose_extreme_margin(dists, mode, expected):
    assert R.choose_extreme(dists, mode) == expected


def test_footprint_helpers():
    a, b = R.footprint(box([0, 0, 0], [2, 1, 1])), R.footprint(box([1, 0, 5], [3, 1, 6]))
    assert R.footprint_area(a) == pytest.approx(2.0)
    assert R.footprint_intersection(a, b) == pytest.approx(1.0)
    assert R.footprint_iou(a, b) == pytest.approx(1 / 3)
    assert R.coverage(b, a) == pytest.approx(0.5)


def test_supported_by_holds_and_its_limits():
    lamp = box([0.4, 0.4, 0.76], [0.6, 0.6, 1.2])
    assert R.supported_by(lamp, TABLE) and R.supporting(TABLE, lamp)
    assert R.vertical_relation(lamp, TABLE, "lamp", "table") == "supported_by"
    assert R.vertical_relation(TABLE, lamp, "table", "lamp") == "supporting"
    # gap to the table top beyond 0.15 m: above, not on
    floating = box([0.4, 0.4, 0.95], [0.6, 0.6, 1.2])
    assert not R.supported_by(floating, TABLE) and R.above(floating, TABLE)
    assert R.vertical_relation(floating, TABLE) == "above"
    # anchor covers only 0.25 of the target footprint (coverage rule)
    overhang = box([0.75, 0.0, 0.75], [1.25, 1.0, 0.9])
    assert R.coverage(R.footprint(overhang), R.footprint(TABLE)) == pytest.approx(0.5)
    barely = box([0.875, 0.0, 0.75], [1.375, 1.0, 0.9])
    assert R.coverage(R.footprint(barely), R.footprint(TABLE)) == pytest.approx(0.25)
    assert R.supported_by(overhang, TABLE) and not R.supported_by(barely, TABLE)
    # target much larger than the anchor (area ratio >= 1.5)
    big = box([-0.5, -0.5, 0.75], [1.5, 1.5, 0.9])
    assert not R.supported_by(big, TABLE)
    # class rules: a table cannot support a bed; a cup cannot support anything
    assert R.vertical_relation(lamp, TABLE, "lamp", "cup") != "supported_by"


def test_above_below_and_footprint_iou_floor():
    light = box([0.3, 0.3, 2.4], [0.7, 0.7, 2.6])
    assert R.above(light, TABLE) and R.below(TABLE, light)
    assert R.vertical_relation(TABLE, light) == "below"
    beside = box([1.2, 0, 2.4], [1.6, 1, 2.6])
    assert R.vertical_relation(beside, TABLE) is None
    # clearance must exceed 0.06 m
    low = box([0.3, 0.3, 0.80], [0.7, 0.7, 1.0])
    assert not R.above(low, TABLE)
    # footprint overlap over the smaller footprint must exceed 0.2
    edge = box([0.9, 0.0, 2.0], [1.9, 1.0, 2.2])  # 0.1 of its 1 m^2 over the table
    assert not R.above(edge, TABLE)


def test_heavily_intersecting():
    a, b = box([0, 0, 0], [1, 1, 1]), box([0.5, 0, 0], [1.5, 1, 1])
    assert R.heavily_intersecting([a, b])
    c = box([0.8, 0, 0], [1.8, 1, 1])
    assert not R.heavily_intersecting([a, c])


SOFA = box([-2.0, 0, 0], [-1.0, 1, 0.8])
CABINET = box([1.0, 0, 0], [2.0, 1, 1.0])


def test_between_hull_rule_and_ambiguity_band():
    mid = box([-0.25, 0.25, 0], [0.25, 0.75, 0.5])
    assert R.hull_coverage(mid, SOFA, CABINET) == pytest.approx(1.0)
    assert R.between(mid, SOFA, CABINET) is True
    # 70 % inside the hull (it sticks out in +y)
    out70 = box([-0.25, 0.65, 0], [0.25, 1.15, 0.5])
    assert R.hull_coverage(out70, SOFA, CABINET) == pytest.approx(0.7)
    assert R.between(out70, SOFA, CABINET) is True
    # 30 % inside: ambiguous
    out30 = box([-0.25, 0.85, 0], [0.25, 1.35, 0.5])
    assert R.hull_coverage(out30, SOFA, CABINET) == pytest.approx(0.3)
    assert R.between(out30, SOFA, CABINET) is None
    # 5 % inside: not between
    out05 = box([-0.25, 0.975, 0], [0.25, 1.475, 0.5])
    assert R.between(out05, SOFA, CABINET) is False


def test_between_other_conditions():
    # overlaps the sofa's footprint by more than 0.1 of its area
    touching = box([-1.2, 0.25, 0], [-0.7, 0.75, 0.5])
    assert R.between(touching, SOFA, CABINET) is False
    # floating high above both anchors: no z overlap
    high = box([-0.25, 0.25, 2.0], [0.25, 0.75, 2.5])
    assert R.between(high, SOFA, CABINET) is False
    # anchors with intersecting footprints are no valid pair
    assert R.between(box([0, 0, 0], [0.1, 0.1, 0.5]), SOFA, box([-1.5, 0, 0], [2, 1, 1])) is False
    mid = box([-0.25, 0.25, 0], [0.25, 0.75, 0.5])
    assert R.far_from_distractors(mid, [box([1.0, 0, 0], [1.2, 0.2, 0.5])])
    assert not R.far_from_distractors(mid, [box([-0.1, 0.3, 0], [0.4, 0.8, 0.5])])


def test_resolve_on_clouds():
    anchor = box_points([0, 0, 0], [1, 1, 0.75])
    near = box_points([1.2, 0, 0], [1.6, 0.4, 0.9])
    mid = box_points([1.8, 0, 0], [2.2, 0.4, 0.9])
    far = box_points([3.0, 0, 0], [3.4, 0.4, 0.9])
    cands = {4: near, 5: mid, 6: far}
    assert R.resolve("closest", cands, [anchor]) == 4
    assert R.resolve("farthest", cands, [anchor]) == 6
    assert R.resolve("closest", {4: near, 5: box_points([1.3, 0, 0], [1.7, 0.4, 0.9])}, [anchor]) is None
    on = box_points([0.3, 0.3, 0.76], [0.5, 0.5, 1.0])
    assert R.resolve("supported_by", {1: on, 2: near}, [anchor]) == 1
    assert R.resolve("supported_by", {1: on, 2: on + 0.01}, [anchor]) is None  # two hold
    assert R.resolve("below", {1: on}, [anchor]) is None
    sofa, cab = box_points([-2, 0, 0], [-1, 1, 0.8]), box_points([1, 0, 0], [2, 1, 1])
    inside = box_points([-0.25, 0.25, 0], [0.25, 0.75, 0.5])
    outside = box_points([-0.25, 3.0, 0], [0.25, 3.5, 0.5])
    amb = box_points([-0.25, 0.85, 0], [0.25, 1.35, 0.5])
    assert R.resolve("between", {1: inside, 2: outside}, [sofa, cab]) == 1
    assert R.resolve("between", {1: inside, 2: amb}, [sofa, cab]) is None
    assert R.resolve("closest", {}, [anchor]) is None
    with pytest.raises(ValueError):
        R.resolve("between", {1: inside}, [sofa])
    with pytest.raises(ValueError):
        R.resolve("left_of", {1: inside}, [sofa])


# Sr3D's NEXT_TO: within 1.2 m and no other object with over half its footprint in the hull.
TABLE, CHAIR = box([0, 0, 0], [1, 1, 0.75]), box([1.3, 0, 0], [1.8, 0.5, 0.9])


@pytest.mark.parametrize("distance, others, expected", [
    (0.3, [], True),
    (1.2, [], True),
    (1.21, [], False),
    (0.3, [box([1.05, 0.1, 0], [1.25, 0.3, 0.5])], False),   # a bin wedged between them
    (0.3, [box([1.1, 0.6, 0], [1.3, 1.2, 0.5])], True),    # 46% of its footprint in the hull
    (0.3, [box([1.0, 0.05, 0], [1.28, 0.45, 0.5])], False),  # all of it inside
    (0.3, [box([5, 5, 0], [6, 6, 1])], True),               # far away
])
def test_next_to(distance, others, expected):
    assert R.next_to(CHAIR, TABLE, distance, others) is expected


@pytest.mark.parametrize("centre, expected", [
    ((0.0, 0.0), True), ((0.0, 0.5), True), ((0.0, 1.2), False), ((-1.5, 0.5), False),
    ((1.8, 0.0), True), ((2.3, 0.0), False), ((0.0, -0.8), True),
])
def test_in_center(centre, expected):
    a, b = box([-2.5, -0.5, 0], [-1.5, 0.5, 1]), box([1.5, -0.5, 0], [2.5, 0.5, 1])  # centres (+-2, 0)
    x, y = centre
    t = box([x - 0.1, y - 0.1, 0], [x + 0.1, y + 0.1, 0.5])
    # angle seen from each anchor: atan(|y| / 2) must stay below 30 degrees, and both anchors count
    assert R.in_center(t, a, b) is expected
