"""3D evidence the oracle gathers from the frames of one question.

For every frame it is shown, the oracle finds the instances visible in
``Frame.truth`` (at least ``MIN_PIXEL_FRACTION`` of the image), their mask
boxes, whether the image border cuts them, and their points: the truth mask
back-projected with the frame's depth and pose (large instances on a pixel
grid, at most ~``POINT_BUDGET`` points per frame; small ones at full
resolution). Points of one instance (same scan id and objectId) are pooled
over all frames of the question: re-identifying an object across the frames of
one scan is part of perfect recognition. Nothing else is read: no mesh, no
object list, no target id.

Visibility of an instance in a frame = its pixel count, halved when its mask
touches the image border (the view cuts it).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy import ndimage

from cgb.benchmark.relations import resolve as _resolve
from cgb.env.truth import truth_of
from cgb.frame import Frame
from cgb.perception.oracle.text import normalize_category

RELATION_SOURCE = "cgb.benchmark.relations"
"""Where the Sr3D rules the oracle applies come from."""
MIN_PIXEL_FRACTION = 0.0005
"""An instance counts as visible from this share of the image's pixels (0.05%)."""
BORDER_PENALTY = 0.5
"""Visibility factor of a mask that touches the image border."""
POINT_BUDGET = 40_000
"""Approximate number of back-projected points kept per frame."""


@dataclass(frozen=True)
class FrameEvidence:
    """What one frame shows, per instance id (only instances above the pixel minimum)."""

    scan_id: str
    pixels: dict[int, int]
    """id -> mask pixel count."""
    bboxes: dict[int, tuple[int, int, int, int]]
    """id -> mask box (u0, v0, u1, v1), inclusive pixel centres."""
    cut: dict[int, bool]
    """id -> mask touches the image border."""
    points: dict[int, np.ndarray]
    """id -> (N, 3) float32 world points, metres (may be empty where depth is 0)."""

    def score(self, obj_id: int) -> float:
        """Visibility of ``obj_id`` in this frame (0 when not visible)."""
        n = self.pixels.get(obj_id, 0)
        return n * (BORDER_PENALTY if self.cut.get(obj_id, False) else 1.0)


_CACHE: weakref.WeakKeyDictionary[Frame, FrameEvidence] = weakref.WeakKeyDictionary()


def require_truth(frame: Frame) -> np.ndarray:
    """The frame's instance image, or a clear error.

    Frames a method hands over carry none themselves: the environment filed
    their instance image with the evaluator's channel (``cgb.env.truth``).
    """
    truth = truth_of(frame)
    if truth is None:
        raise ValueError(
            f"oracle perception: frame {frame.frame_id} of scan {frame.scan_id!r} has no instance image "
            "(only frames from env.observe / env.memory, or frames with Frame.truth, can be judged)"
        )
    return truth


def frame_evidence(frame: Frame) -> FrameEvidence:
    """Evidence of one frame (computed once per frame object)."""
    cached = _CACHE.get(frame)
    if cached is not None:
        return cached
    truth = np.asarray(require_truth(frame))
    if truth.min(initial=0) < 0:
        raise ValueError(f"oracle perception: frame {frame.frame_id}: negative ids in Frame.truth")
    h, w = truth.shape
    counts = np.bincount(truth.ravel())
    min_px = max(1, int(np.ceil(MIN_PIXEL_FRACTION * h * w)))
    ids = [int(i) for i in np.nonzero(counts >= min_px)[0] if i != 0]
    slices = ndimage.find_objects(truth)
    bboxes: dict[int, tuple[int, int, int, int]] = {}
    cut: dict[int, bool] = {}
    for i in ids:
        sv, su = slices[i - 1]
        box = (su.start, sv.start, su.stop - 1, sv.stop - 1)
        bboxes[i] = box
        cut[i] = box[0] == 0 or box[1] == 0 or box[2] == w - 1 or box[3] == h - 1
    # Big instances on a pixel grid, small ones at full resolution.
    stride = max(1, int(np.ceil(np.sqrt(h * w / POINT_BUDGET))))
    small = np.zeros(len(counts), bool)
    for i in ids:
        small[i] = counts[i] < 400 * stride * stride
    keep = np.zeros(len(counts), bool)
    keep[ids] = True
    grid = np.zeros((h, w), bool)
    grid[::stride, ::stride] = True
    sel = keep[truth] & (small[truth] | grid) & (frame.depth > 0)
    pts = frame.intrinsics.backproject(frame.depth, frame.pose, sel)
    pt_ids = truth[sel]
    order = np.argsort(pt_ids, kind="stable")
    sorted_ids = pt_ids[order]
    points: dict[int, np.ndarray] = {}
    for i in ids:
        lo, hi = np.searchsorted(sorted_ids, [i, i + 1])
        points[i] = pts[order[lo:hi]]
    ev = FrameEvidence(
        scan_id=frame.scan_id,
        pixels={i: int(counts[i]) for i in ids},
        bboxes=bboxes,
        cut=cut,
        points=points,
    )
    _CACHE[frame] = ev
    return ev


@dataclass
class Instance:
    """One recognised object, pooled over the frames of a question."""

    scan_id: str
    obj_id: int
    category: str
    """Category from the label map, as given."""
    views: dict[int, float] = field(default_factory=dict)
    """Frame index (in the question's frames) -> visibility there."""
    _parts: list[np.ndarray] = field(default_factory=list, repr=False)

    @property
    def key(self) -> tuple[str, int]:
        return (self.scan_id, self.obj_id)

    @property
    def best_frame(self) -> int:
        """Index of the frame that shows it best (ties: the earliest)."""
        return max(self.views, key=lambda k: (self.views[k], -k))

    @property
    def score(self) -> float:
        """Its best single-frame visibility."""
        return self.views[self.best_frame]

    @cached_property
    def points(self) -> np.ndarray:
        """(N, 3) float32 pooled world points, metres."""
        if not self._parts:
            return np.zeros((0, 3), np.float32)
        return np.concatenate(self._parts)

    @property
    def centroid(self) -> np.ndarray | None:
        """(3,) mean of the pooled points, or None without depth."""
        return None if len(self.points) == 0 else self.points.mean(axis=0)


@dataclass
class Resolution:
    """Outcome of resolving a query's relation on the evidence."""

    winner: Instance | None
    """The target-class instance satisfying the relation, if exactly one does."""
    candidates: list[Instance]
    """Every target-class instance seen, most visible first."""
    anchors_seen: bool
    """True when every anchor class was seen (in a scan with candidates)."""


class Evidence:
    """Instances recognised in a list of frames, with pooled 3D points."""

    def __init__(self, frames: list[Frame], labels: dict[str, dict[int, str]]) -> None:
        self.frames = list(frames)
        self.per_frame = [frame_evidence(f) for f in self.frames]
        self.instances: dict[tuple[str, int], Instance] = {}
        for idx, ev in enumerate(self.per_frame):
            if ev.scan_id not in labels:
                raise ValueError(
                    f"oracle perception: no labels for scan {ev.scan_id!r} (frame {self.frames[idx].frame_id}); "
                    f"the label map has {sorted(labels)[:5]}"
                )
            scan_labels = labels[ev.scan_id]
            for obj_id in ev.pixels:
                category = scan_labels.get(obj_id)
                if category is None:
                    continue  # not an annotated object: nothing to recognise
                inst = self.instances.get((ev.scan_id, obj_id))
                if inst is None:
                    inst = self.instances[(ev.scan_id, obj_id)] = Instance(
                        ev.scan_id, obj_id, category
                    )
                inst.views[idx] = ev.score(obj_id)
                inst._parts.append(ev.points[obj_id])

    def of_class(self, name: str) -> list[Instance]:
        """Instances of category ``name``, most visible first (ties: scan id, object id)."""
        n = normalize_category(name)
        found = [i for i in self.instances.values() if n and normalize_category(i.category) == n]
        return sorted(found, key=lambda i: (-i.score, i.scan_id, i.obj_id))

    def most_visible(self, name: str) -> Instance | None:
        found = self.of_class(name)
        return found[0] if found else None

    def frame_score(self, index: int, name: str) -> float:
        """Best visibility of a ``name`` instance in frame ``index`` (0 if none)."""
        return max((i.views.get(index, 0.0) for i in self.of_class(name)), default=0.0)

    def resolve(self, relation: str, target_class: str, anchor_classes: list[str]) -> Resolution:
        """The target-class instance that satisfies ``relation`` w.r.t. the anchor classes.

        Per scan, the anchor of each class is its most visible instance; the
        relation is resolved among that scan's target-class instances. When
        several scans give a winner, the most visible winner is kept.
        """
        candidates = self.of_class(target_class)
        need = 2 if relation == "between" else 1
        winners: list[Instance] = []
        anchors_seen = False
        if relation and len(anchor_classes) >= need:
            for scan_id in sorted({c.scan_id for c in candidates}):
                anchors = []
                for name in anchor_classes[:need]:
                    inst = next((i for i in self.of_class(name) if i.scan_id == scan_id), None)
                    if inst is not None:
                        anchors.append(inst)
                if len(anchors) < need:
                    continue
                anchors_seen = True
                anchor_keys = {a.key for a in anchors}
                pool = {
                    c.obj_id: c
                    for c in candidates
                    if c.scan_id == scan_id and c.key not in anchor_keys
                }
                clouds = {k: c.points for k, c in pool.items() if len(c.points)}
                if relation in ("closest", "farthest") and len(clouds) == 1:
                    won: int | None = next(
                        iter(clouds)
                    )  # the only one seen is the nearest and farthest
                else:
                    won = _resolve(relation, clouds, [a.points for a in anchors])
                if won is not None:
                    winners.append(pool[won])
        winner = max(winners, key=lambda i: i.score) if winners else None
        return Resolution(winner=winner, candidates=candidates, anchors_seen=anchors_seen)
