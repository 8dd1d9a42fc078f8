"""Sr3D spatial relations between objects of one scan (standardized frame).

Pure geometric tests in the style of ReferIt3D's Sr3D generator: proximity by
minimum point-to-point distance, vertical and support relations from
axis-aligned boxes and their top-view footprints, and "between" from the
convex hull of two anchors' footprints. Boxes are ``Box3D`` in metres with z
up; footprints are ``(4,)`` arrays ``[xmin, ymin, xmax, ymax]``.

Class rules (which categories may support, excluded anchors) are applied by
the description generator; ``vertical_relation`` takes optional categories
so that it can apply the support-class rules too.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.spatial import ConvexHull, QhullError, cKDTree

from cgb.benchmark.record import RELATIONS
from cgb.geometry import Box3D
from cgb.geometry.boxes import clip_convex, polygon_area
from cgb.scenes.categories import CAN_SUPPORT, CANNOT_BE_SUPPORTED

#: Closest / farthest must win by this many metres over the runner-up.
PROXIMITY_MARGIN = 0.2
#: Pairs whose footprints overlap less than this IoU have no vertical relation.
MIN_FOOTPRINT_IOU = 0.001
#: Supported-by: share of the target's footprint the anchor must cover (exclusive).
SUPPORT_COVERAGE = 0.3
#: Supported-by: largest gap between target bottom and anchor top, metres.
SUPPORT_GAP = 0.15
#: Supported-by: target footprint area / anchor footprint area must stay below.
SUPPORT_AREA_RATIO = 1.5
#: Above: smallest clearance between target bottom and anchor top (exclusive), metres.
ABOVE_CLEARANCE = 0.06
#: Above: footprint intersection over the smaller footprint (exclusive).
ABOVE_OVERLAP = 0.2
#: Same-class boxes intersecting by more than this share of either volume make
#: vertical relations of that class unreliable (stacked or nested instances).
SAME_CLASS_INTERSECTION = 0.3
#: Between: share of the target footprint inside the anchors' hull to hold ...
BETWEEN_HULL = 0.51
#: ... and below which it clearly does not (the band in between is ambiguous).
BETWEEN_AMBIGUOUS = 0.1
#: Between: largest share of the target footprint overlapping either anchor.
BETWEEN_ANCHOR_OVERLAP = 0.1
#: Between: smallest z overlap with each anchor, as a share of the target height.
BETWEEN_Z_OVERLAP = 0.2
#: Between: same-class distractors' footprint centres at least this far, metres.
BETWEEN_DISTRACTOR_DISTANCE = 0.3
#: Points per object kept for distance queries (deterministic stride subsample).
MAX_POINTS = 4096

VERTICAL_PRIORITY = ("supported_by", "supporting", "above", "below")


# --- proximity ---------------------------------------------------------------------------

def _thin(points: np.ndarray, limit: int = MAX_POINTS) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(p) > limit:
        p = p[:: int(np.ceil(len(p) / limit))]
    return p


def min_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Minimum point-to-point distance (metres) between (N, 3) and (M, 3) clouds.

    Clouds larger than ``MAX_POINTS`` are thinned by a fixed stride first.
    """
    pa, pb = _thin(a), _thin(b)
    if len(pa) == 0 or len(pb) == 0:
        raise ValueError("min_distance: empty point cloud")
    d, _ = cKDTree(pb).query(pa, k=1)
    return float(d.min())


def min_distances(clouds: Sequence[np.ndarray], anchor: np.ndarray) -> list[float]:
    """``min_distance`` of each cloud to one anchor cloud (the anchor's tree is built once)."""
    pa = _thin(anchor)
    if len(pa) == 0:
        raise ValueError("min_distances: empty anchor cloud")
    tree = cKDTree(pa)
    out = []
    for c in clouds:
        pc = _thin(c)
        if len(pc) == 0:
            raise ValueError("min_distances: empty point cloud")
        out.append(float(tree.query(pc, k=1)[0].min()))
    return out


def choose_extreme(distances: dict[int, float], mode: str, margin: float = PROXIMITY_MARGIN) -> int | None:
    """The id that is clearly closest or farthest, else None.

    Closest: d_0 + margin < d_1 (d sorted ascending); farthest: d_last - margin >
    d_second-to-last. A single candidate wins trivially; no candidate -> None.
    """
    if mode not in ("closest", "farthest"):
        raise ValueError(f"choose_extreme: mode must be closest or farthest, not {mode!r}")
    if not distances:
        return None
    order = sorted(distances, key=lambda k: (distances[k], k))
    if len(order) == 1:
        return order[0]
    if mode == "closest":
        return order[0] if distances[order[0]] + margin < distances[order[1]] else None
    return order[-1] if distances[order[-1]] - margin > distances[order[-2]] else None


# --- footprints --------------------------------------------------------------------------

def footprint(box: Box3D) -> np.ndarray:
    """Top-view footprint of a box: (4,) ``[xmin, ymin, xmax, ymax]``, metres."""
    return np.array([box.min[0], box.min[1], box.max[0], box.max[1]], dtype=np.float64)


def footprint_area(fp: np.ndarray) -> float:
    """Area of a footprint, square metres."""
    return float(max(fp[2] - fp[0], 0.0) * max(fp[3] - fp[1], 0.0))


def footprint_intersection(a: np.ndarray, b: np.ndarray) -> float:
    """Area of the intersection of two footprints, square metres."""
    w = min(a[2], b[2]) - max(a[0], b[0])
    h = min(a[3], b[3]) - max(a[1], b[1])
    return float(max(w, 0.0) * max(h, 0.0))


def footprint_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two footprints (0 when both are empty)."""
    inter = footprint_intersection(a, b)
    union = footprint_area(a) + footprint_area(b) - inter
    return inter / union if union > 0 else 0.0


def coverage(covered: np.ndarray, by: np.ndarray) -> float:
    """Share of footprint ``covered``'s area that lies inside footprint ``by``."""
    area = footprint_area(covered)
    return footprint_intersection(covered, by) / area if area > 0 else 0.0


def _rect(fp: np.ndarray) -> np.ndarray:
    """(4, 2) CCW corners of a footprint."""
    x0, y0, x1, y1 = fp
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)


# --- vertical and support ----------------------------------------------------------------

def supported_by(target: Box3D, anchor: Box3D) -> bool:
    """Target rests on the anchor.

    Footprint IoU >= 0.001, the anchor's footprint covers more than 0.3 of the
    target's, |target.zmin - anchor.zmax| <= 0.15 m and target footprint area /
    anchor footprint area < 1.5.
    """
    ft, fa = footprint(target), footprint(anchor)
    if footprint_iou(ft, fa) < MIN_FOOTPRINT_IOU:
        return False
    area_a = footprint_area(fa)
    if area_a <= 0 or footprint_area(ft) / area_a >= SUPPORT_AREA_RATIO:
        return False
    if coverage(ft, fa) <= SUPPORT_COVERAGE:
        return False
    return abs(target.min[2] - anchor.max[2]) <= SUPPORT_GAP


def supporting(target: Box3D, anchor: Box3D) -> bool:
    """Target holds the anchor up: ``supported_by`` with the roles swapped."""
    return supported_by(anchor, target)


def above(target: Box3D, anchor: Box3D) -> bool:
    """Target is higher than the anchor and over it.

    Footprint IoU >= 0.001, target.zmin - anchor.zmax > 0.06 m and footprint
    intersection / smaller footprint area > 0.2.
    """
    ft, fa = footprint(target), footprint(anchor)
    if footprint_iou(ft, fa) < MIN_FOOTPRINT_IOU:
        return False
    if target.min[2] - anchor.max[2] <= ABOVE_CLEARANCE:
        return False
    smaller = min(footprint_area(ft), footprint_area(fa))
    return smaller > 0 and footprint_intersection(ft, fa) / smaller > ABOVE_OVERLAP


def below(target: Box3D, anchor: Box3D) -> bool:
    """Target is under the anchor: ``above`` with the roles swapped."""
    return above(anchor, target)


def vertical_relation(
    target: Box3D, anchor: Box3D, target_category: str | None = None, anchor_category: str | None = None
) -> str | None:
    """The one vertical/support relation of the pair, by priority, or None.

    Priority supported_by > supporting > above > below. With categories given,
    supported_by needs an anchor that can support and a target that can be
    supported; supporting the mirror (``cgb.scenes.categories`` lists).
    """
    def ok_support(top: str | None, bottom: str | None) -> bool:
        if top is None or bottom is None:
            return True
        return bottom in CAN_SUPPORT and top not in CANNOT_BE_SUPPORTED

    if supported_by(target, anchor) and ok_support(target_category, anchor_category):
        return "supported_by"
    if supporting(target, anchor) and ok_support(anchor_category, target_category):
        return "supporting"
    if above(target, anchor):
        return "above"
    if below(target, anchor):
        return "below"
    return None


def box_intersection_volume(a: Box3D, b: Box3D) -> float:
    """Volume of the intersection of two boxes, cubic metres."""
    lo, hi = np.maximum(a.min, b.min), np.minimum(a.max, b.max)
    return float(np.prod(np.clip(hi - lo, 0, None)))


def heavily_intersecting(boxes: Sequence[Box3D], ratio: float = SAME_CLASS_INTERSECTION) -> bool:
    """True when two boxes intersect by more than ``ratio`` of either's volume.

    Applied to the instances of one class: such a class gets no vertical or
    support descriptions in that scan (stacked instances confuse the relation).
    """
    for i in range(len(boxes)):
        for j in range(i + 1, len(boxes)):
            inter = box_intersection_volume(boxes[i], boxes[j])
            if inter <= 0:
                continue
            small = min(boxes[i].volume, boxes[j].volume)
            if small <= 0 or inter / small > ratio:
                return True
    return False


# --- between -----------------------------------------------------------------------------

def _hull(a: Box3D, b: Box3D) -> np.ndarray | None:
    """(K, 2) CCW convex hull of two boxes' footprints; None when degenerate."""
    pts = np.vstack([_rect(footprint(a)), _rect(footprint(b))])
    try:
        return pts[ConvexHull(pts).vertices]  # CCW in 2D
    except QhullError:  # degenerate (collinear) footprints: no area between them
        return None


def _share_in(box: Box3D, hull: np.ndarray | None) -> float:
    """Share of a box's footprint inside a convex polygon."""
    fp = footprint(box)
    area = footprint_area(fp)
    if area <= 0 or hull is None:
        return 0.0
    return polygon_area(clip_convex(_rect(fp), hull)) / area


def hull_coverage(target: Box3D, anchor_a: Box3D, anchor_b: Box3D) -> float:
    """Share of the target footprint inside the convex hull of both anchors' footprints."""
    return _share_in(target, _hull(anchor_a, anchor_b))


def _z_overlap(a: Box3D, b: Box3D) -> float:
    return float(max(0.0, min(a.max[2], b.max[2]) - max(a.min[2], b.min[2])))


def between(target: Box3D, anchor_a: Box3D, anchor_b: Box3D) -> bool | None:
    """Whether the target lies between two anchors: True, False or None (ambiguous).

    False when the anchors' footprints intersect, when the target overlaps
    either anchor's footprint by more than 0.1 of its area, or when its z
    overlap with either anchor is below 0.2 of its height. Otherwise the share
    of its footprint inside the hull of the anchors' footprints decides:
    >= 0.51 True, 0.1..0.51 None (ambiguous: drop the combination), else False.
    """
    fa, fb, ft = footprint(anchor_a), footprint(anchor_b), footprint(target)
    if footprint_intersection(fa, fb) > 0:
        return False
    if coverage(ft, fa) > BETWEEN_ANCHOR_OVERLAP or coverage(ft, fb) > BETWEEN_ANCHOR_OVERLAP:
        return False
    height = float(target.size[2])
    need = BETWEEN_Z_OVERLAP * height
    if height <= 0 or _z_overlap(target, anchor_a) < need or _z_overlap(target, anchor_b) < need:
        return False
    share = hull_coverage(target, anchor_a, anchor_b)
    if share >= BETWEEN_HULL:
        return True
    if share > BETWEEN_AMBIGUOUS:
        return None
    return False


def far_from_distractors(target: Box3D, distractors: Sequence[Box3D]) -> bool:
    """Between: every same-class distractor's footprint centre is >= 0.3 m from the target's."""
    c = target.center[:2]
    return all(np.linalg.norm(d.center[:2] - c) >= BETWEEN_DISTRACTOR_DISTANCE for d in distractors)


# --- wording conditions (which Sr3D phrases fit) ------------------------------------------

#: "Next to": the target is at most this far from the anchor, metres.
NEXT_TO_DISTANCE = 1.2
#: "Next to": no other object has more than this share of its footprint between them.
NEXT_TO_BLOCKING = 0.5
#: "In the middle of": the target's centre is within this angle of the anchor-anchor line, degrees.
IN_CENTER_ANGLE = 30.0


def next_to(target: Box3D, anchor: Box3D, distance: float, others: Sequence[Box3D]) -> bool:
    """Closest target right beside its anchor (Sr3D's NEXT_TO condition).

    ``distance`` is the target-anchor minimum point distance; true when it is
    at most 1.2 m and no other object has more than half of its footprint
    inside the convex hull of the target's and the anchor's footprints.
    """
    if distance > NEXT_TO_DISTANCE:
        return False
    hull = _hull(target, anchor)
    return all(_share_in(o, hull) <= NEXT_TO_BLOCKING for o in others)


def in_center(target: Box3D, anchor_a: Box3D, anchor_b: Box3D) -> bool:
    """Between target in the middle of its anchors (Sr3D's IN_CENTER condition).

    Seen from each anchor's footprint centre, the direction to the target's is
    less than 30 degrees from the direction to the other anchor. (Sr3D also
    asks for an angle above 0, which drops the exactly centred case; we keep it.)
    """
    t, a, b = target.center[:2], anchor_a.center[:2], anchor_b.center[:2]

    def angle(origin: np.ndarray, to: np.ndarray, p: np.ndarray) -> float:
        u, v = to - origin, p - origin
        nu, nv = np.linalg.norm(u), np.linalg.norm(v)
        if nu == 0 or nv == 0:
            return 180.0  # coincident centres: no direction, not in the middle
        return float(np.degrees(np.arccos(np.clip(np.dot(u, v) / (nu * nv), -1.0, 1.0))))

    return all(angle(o, other, t) < IN_CENTER_ANGLE for o, other in ((a, b), (b, a)))


# --- resolving a relation on (partial) clouds ---------------------------------------------

def resolve(relation: str, candidates: dict[int, np.ndarray], anchors: list[np.ndarray]) -> int | None:
    """The single candidate satisfying ``relation`` w.r.t. the anchor cloud(s), else None.

    ``candidates`` maps an object id to its (N, 3) points (possibly partial,
    e.g. back-projected from a few frames); ``anchors`` holds one cloud, two for
    ``between``. Closest/farthest: ``choose_extreme`` with the 0.2 m margin on
    minimum point distances. Vertical/support: the one candidate for which the
    predicate holds (no priority, no class rules). Between: the one candidate
    whose verdict is True, None if another is True or ambiguous.
    """
    if relation not in RELATIONS:
        raise ValueError(f"resolve: unknown relation {relation!r}")
    need = 2 if relation == "between" else 1
    if len(anchors) < need:
        raise ValueError(f"resolve: {relation} needs {need} anchor cloud(s), got {len(anchors)}")
    cands = {k: np.asarray(v, dtype=np.float64).reshape(-1, 3) for k, v in candidates.items()}
    cands = {k: v for k, v in cands.items() if len(v)}
    anchor_pts = [np.asarray(a, dtype=np.float64).reshape(-1, 3) for a in anchors[:need]]
    if not cands or any(len(a) == 0 for a in anchor_pts):
        return None
    if relation in ("closest", "farthest"):
        dist = dict(zip(cands, min_distances(list(cands.values()), anchor_pts[0]), strict=True))
        return choose_extreme(dist, relation)
    boxes = {k: Box3D.from_points(v) for k, v in cands.items()}
    anchor_boxes = [Box3D.from_points(a) for a in anchor_pts]
    if relation == "between":
        verdicts = {k: between(b, *anchor_boxes) for k, b in boxes.items()}
        hits = [k for k, v in verdicts.items() if v]
        if len(hits) != 1 or any(v is None for v in verdicts.values()):
            return None
        return hits[0]
    test = {"supported_by": supported_by, "supporting": supporting, "above": above, "below": below}[relation]
    hits = [k for k, b in boxes.items() if test(b, anchor_boxes[0])]
    return hits[0] if len(hits) == 1 else None
