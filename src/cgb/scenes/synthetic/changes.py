"""Rescans: realistic changes of a furnished room between two visits.

A rescan starts from the reference layout and moves 10-30% of the movable
objects rigidly (a translation of at least 0.25 m, maybe a turn about z;
objects on furniture hop to another spot or another support; furniture takes
what rests on it along), removes a few objects and brings in a few new ones
(new ids). Large furniture rarely moves, fixtures never. Every change is
checked with the same collision rules as the furnishing, and every moved
object's box centre shifts by more than ``cgb.scenes.model.MOVE_TOLERANCE``
so that the geometric change status agrees with the recorded one.
"""

from __future__ import annotations

import itertools
import math
from collections import Counter
from dataclasses import dataclass, field, replace

import numpy as np

from cgb.scenes.model import MOVE_TOLERANCE
from cgb.scenes.synthetic.layout import WALL_YAW, Layout, Placed, boxes_overlap, wall_point
from cgb.scenes.synthetic.rooms import FLOOR_ADDS, SMALL, Furnisher

#: Relative chance that a rescan moves (or removes) an object of a category; 0 = fixed.
MOVE_WEIGHT = {
    "door": 0.0, "window": 0.0, "curtain": 0.0, "radiator": 0.0, "fireplace": 0.0, "counter": 0.0,
    "refrigerator": 0.0, "oven": 0.0, "picture": 0.0, "clock": 0.0, "ceiling light": 0.0,
    "kitchen cabinet": 0.0,
    "bed": 0.05, "wardrobe": 0.05, "sofa": 0.1, "shelf": 0.1, "tv stand": 0.2, "rug": 0.2,
    "cabinet": 0.3, "desk": 0.3, "table": 0.4, "nightstand": 0.5, "armchair": 0.6,
}
#: Box-centre shift (metres) a move must exceed, with a margin over the status tolerance.
MIN_SHIFT = MOVE_TOLERANCE + 0.03


def move_weight(category: str) -> float:
    return MOVE_WEIGHT.get(category, 1.0)


@dataclass
class Changes:
    """What a rescan changed relative to the reference."""

    moved: list[int] = field(default_factory=list)
    removed: list[int] = field(default_factory=list)
    added: list[int] = field(default_factory=list)


def _centre(p: Placed) -> np.ndarray:
    lo, hi = p.aabb()
    return (lo + hi) / 2


def _follow(old: Placed, new: Placed, kid: Placed) -> Placed:
    """``kid`` carried along by its support moving from ``old`` to ``new``."""
    delta = new.matrix() @ np.linalg.inv(old.matrix())
    x, y, z = delta[:3, :3] @ np.array([kid.x, kid.y, kid.z]) + delta[:3, 3]
    return replace(kid, x=float(x), y=float(y), z=float(z), yaw=kid.yaw + (new.yaw - old.yaw))


def _propose(f: Furnisher, obj: Placed) -> Placed | None:
    rng, lay = f.rng, f.layout
    group = {obj.id} | {k.id for k in lay.children(obj.id)}
    if obj.mount == "on":
        sup = lay.objects.get(obj.support or -1)
        if sup is None or rng.uniform() < 0.5:
            supports = [o for o in lay.objects.values() if o.shape.surfaces and o.mount != "on" and o.id not in group]
            if not supports:
                return None
            sup = supports[int(rng.integers(len(supports)))]
        return f.propose_on(obj.shape, sup, ignore=group, oid=obj.id, tries=8)
    if obj.mount != "floor":
        return None
    if obj.wall is not None:
        w = obj.wall if rng.uniform() < 0.7 else int(rng.integers(4))
        sx, sy, _ = obj.shape.size
        span = f.room.wall_length(w) / 2 - sy / 2 - 0.05
        if span <= 0:
            return None
        x, y = wall_point(f.room, w, float(rng.uniform(-span, span)), sx / 2 + 0.005)
        return replace(obj, x=float(x), y=float(y), yaw=WALL_YAW[w], wall=w)
    d, a = rng.uniform(0.3, 1.5), rng.uniform(0, 2 * np.pi)
    turn = float(rng.uniform(-np.pi / 2, np.pi / 2)) if rng.uniform() < 0.6 else 0.0
    return replace(obj, x=obj.x + d * math.cos(a), y=obj.y + d * math.sin(a), yaw=obj.yaw + turn)


def try_move(f: Furnisher, obj: Placed, tries: int = 12) -> list[int]:
    """Move ``obj`` (and what rests on it) somewhere valid; returns the moved ids (empty on failure)."""
    lay = f.layout
    kids = lay.children(obj.id)
    group = {obj.id} | {k.id for k in kids}
    for _ in range(tries):
        cand = _propose(f, obj)
        if cand is None or not lay.fits(cand, ignore=group):
            continue
        new_kids = [_follow(obj, cand, k) for k in kids]
        if not all(lay.fits(k, ignore=group) for k in new_kids):
            continue
        # Turning a support turns its load: the boxes of rotated neighbours may now overlap.
        if any(boxes_overlap(a.aabb(), b.aabb()) for a, b in itertools.combinations(new_kids, 2)):
            continue
        pairs = [(obj, cand), *zip(kids, new_kids, strict=True)]
        if any(np.linalg.norm(_centre(a) - _centre(b)) <= MIN_SHIFT for a, b in pairs):
            continue
        for _, b in pairs:
            lay.objects[b.id] = b
        return [b.id for _, b in pairs]
    return []


def _weighted_order(rng: np.random.Generator, ids: list[int], weights: list[float]) -> list[int]:
    """A random order in which heavier ids tend to come first (weighted sampling without replacement)."""
    w = np.asarray(weights, float)
    keys = rng.uniform(size=len(ids)) ** (1.0 / np.maximum(w, 1e-9))
    return [ids[i] for i in np.argsort(-keys, kind="stable")]


def _add_one(f: Furnisher, kind: str) -> Placed | None:
    lay, rng = f.layout, f.rng
    if rng.uniform() < 0.6:
        supports = [o for o in lay.objects.values() if o.shape.surfaces and o.mount != "on"]
        if supports:
            cats = SMALL[kind]
            sup = supports[int(rng.integers(len(supports)))]
            return f.on(f.make(cats[int(rng.integers(len(cats)))]), sup)
    cat = FLOOR_ADDS[int(rng.integers(len(FLOOR_ADDS)))]
    kw = {"floor": True} if cat == "plant" else {"small": False} if cat == "box" else {}
    shape = f.make(cat, **kw)
    return f.against_wall(shape, gap=0.05, tries=10) or f.free(shape, tries=20)


def make_rescan(reference: Layout, rng: np.random.Generator, next_id: int,
                detail: int = 1) -> tuple[Layout, Changes, int]:
    """A changed copy of ``reference``, what changed, and the next free object id.

    Raises ``RuntimeError`` when no object could be moved or no object removed
    or added (a room too cramped to change); callers retry with another seed.
    """
    lay = reference.copy()
    f = Furnisher(lay, rng, next_id, detail)
    ch = Changes()
    movable = [o for o in lay.objects.values() if move_weight(o.category) > 0]
    target = max(1, int(round(rng.uniform(0.1, 0.3) * len(movable))))
    counts = Counter(o.merged for o in lay.objects.values())
    order = _weighted_order(rng, [o.id for o in movable], [move_weight(o.category) for o in movable])
    anchors = [i for i in order if counts[lay.objects[i].merged] == 1]
    if anchors and rng.uniform() < 0.7:  # move a one-of-a-kind object (an anchor) first
        order.remove(anchors[0])
        order.insert(0, anchors[0])
    done: set[int] = set()
    budget = max(target + 2, int(1.5 * target))  # a support takes its load along: allow a little over
    for oid in order:
        if len(done) >= target:
            break
        if oid in done or len(done) + 1 + len(lay.children(oid)) > budget:
            continue
        done.update(try_move(f, lay.objects[oid]))
    ch.moved = sorted(done)
    if not ch.moved:
        raise RuntimeError("rescan: no object could be moved")

    n_remove, n_add = int(rng.integers(0, 3)), int(rng.integers(0, 3))
    if n_remove + n_add == 0:
        n_remove, n_add = (1, 0) if rng.uniform() < 0.5 else (0, 1)
    leaves = [o.id for o in lay.objects.values()
              if move_weight(o.category) > 0 and o.id not in done and not lay.children(o.id)]
    for oid in _weighted_order(rng, leaves, [move_weight(lay.objects[i].category) for i in leaves])[:n_remove]:
        del lay.objects[oid]
        ch.removed.append(oid)
    for _ in range(n_add * 3):
        if len(ch.added) >= n_add:
            break
        p = _add_one(f, reference.room.kind)
        if p is not None:
            ch.added.append(p.id)
    if not ch.removed and not ch.added:
        raise RuntimeError("rescan: no object could be removed or added")
    ch.removed.sort()
    return lay, ch, f.next_id


def nudge_statics(lay: Layout, reference: Layout, ch: Changes, rng: np.random.Generator,
                  share: tuple[float, float], shift: tuple[float, float], yaw_deg: float) -> list[int]:
    """Shift some static movable objects of a rescan by a few centimetres; nobody annotates these.

    A share (drawn from ``share``) of the movable objects that stayed is moved
    horizontally by a distance in ``shift`` (metres) and turned by up to
    ``yaw_deg``; what rests on them goes along. Every nudged box centre moves by
    less than ``MOVE_TOLERANCE`` - 1 cm, so the change stays below what counts
    as moved. Returns the nudged ids (what rests on a nudged object included).
    """
    hi_share = share[1]
    if hi_share <= 0 or shift[1] <= 0:
        return []
    changed = set(ch.moved) | set(ch.added)
    cands = [o.id for o in lay.objects.values() if o.id in reference.objects and o.id not in changed
             and move_weight(o.category) > 0 and o.mount in ("floor", "on")
             and not any(k.id in changed for k in lay.children(o.id))]
    n = int(round(float(rng.uniform(*share)) * len(cands)))
    nudged: list[int] = []
    for oid in sorted(rng.choice(cands, size=n, replace=False).tolist()) if n else []:
        if oid in nudged:
            continue
        obj = lay.objects[oid]
        kids = lay.children(oid)
        group = {oid} | {k.id for k in kids}
        for _ in range(4):
            d, a = float(rng.uniform(*shift)), float(rng.uniform(0, 2 * math.pi))
            turn = math.radians(float(rng.uniform(-yaw_deg, yaw_deg)))
            cand = replace(obj, x=obj.x + d * math.cos(a), y=obj.y + d * math.sin(a), yaw=obj.yaw + turn)
            new_kids = [_follow(obj, cand, k) for k in kids]
            pairs = [(obj, cand), *zip(kids, new_kids, strict=True)]
            if not lay.fits(cand, ignore=group) or not all(lay.fits(k, ignore=group) for k in new_kids):
                continue
            if any(np.linalg.norm(_centre(a_) - _centre(b_)) >= MOVE_TOLERANCE - 0.01 for a_, b_ in pairs):
                continue
            for _, b_ in pairs:
                lay.objects[b_.id] = b_
            nudged.extend(b_.id for _, b_ in pairs)
            break
    return sorted(nudged)
