"""What memory says about the query, before a single step is taken (all free).

* one detector pass over the memory frames for the target and anchor classes;
* the target as memory shows it: VLM-Grounder's image selection over a short
  list of the frames where the target class was detected (each remembered
  look-alike's two best views, those that also show an anchor first: fewer
  stitched images, each candidate still shown), the box choice (with the chooser's
  description), the segmenter, and the remembered cloud fused over every
  memory frame that sees it (``projection.fuse_ensemble``); a pick that fails
  the 3D sanity check against the anchors (``cag.relation``) is re-asked
  without that image;
* each anchor: the VLM names the memory images that show it best (MCG's
  retrieval question); the cluster of its class's detections found most in
  them (ties: support) is segmented and fused the same way;
* how many target-class objects memory holds (detections clustered in 3D and
  kept when seen in two frames or more: a detector's false box rarely repeats),
  which tells a unique query from a "multiple" one;
* the verification view: the memory frame whose pose, revisited today, shows
  the target and the anchors together best per second of motion.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cgb.frame import Frame
from cgb.methods import projection as proj
from cgb.methods.base import frame_key
from cgb.methods.cag.coverage import motion_seconds
from cgb.methods.cag.relation import plausible
from cgb.methods.context import EpisodeContext, frame_by_id, ids_of
from cgb.methods.grounder import choose_box, detect_views, segment_target, select_image, subsample
from cgb.perception.detections import Detections2D
from cgb.perception.questions import QueryAnalysisAnswer, UnverifiableRetrieval


@dataclass
class Remembered:
    """One object as memory shows it."""

    frame: Frame
    """The memory frame it was found in."""
    box2d: np.ndarray
    """(4,) xyxy pixels in ``frame``."""
    points: np.ndarray
    """(N, 3) float32 cloud fused over the memory views that see it, world metres."""
    views: list[Frame] = field(default_factory=list)
    """Memory frames that see it (``frame`` first)."""
    description: str = ""
    """The chooser's description of it in ``frame`` (target only)."""

    @property
    def centroid(self) -> np.ndarray:
        return self.points.mean(axis=0)


@dataclass
class MemoryView:
    """Memory's answer to the query."""

    detections: list[Detections2D]
    """Per memory frame, detections of the target and anchor classes."""
    target: Remembered | None = None
    anchors: list[Remembered] = field(default_factory=list)
    """The anchors found, in the query's order (missing ones left out)."""
    target_instances: int = 0
    """Distinct target-class objects memory holds (clustered detections)."""
    clearest: Frame | None = None
    """The memory frame with the largest target-class detection (for the fallback)."""
    plausible: bool = False
    """The target passed the 3D sanity check against the anchors (``relation.plausible``)."""


def box_extent(frame: Frame, box: np.ndarray, point: np.ndarray) -> float:
    """Approximate size (m) of the object in ``box``: its larger pixel side at ``point``'s depth."""
    z = float(np.linalg.norm(point - frame.pose.position))
    k = frame.intrinsics
    return max(float(box[2] - box[0]) / k.fx, float(box[3] - box[1]) / k.fy) * z


def box_point(frame: Frame, box: np.ndarray) -> np.ndarray | None:
    """(3,) world point at the median depth of the central third of ``box``, or None without depth."""
    x0, y0, x1, y1 = (float(v) for v in box)
    h, w = frame.shape
    u0, u1 = int(max(0, x0 + (x1 - x0) / 3)), int(min(w, x1 - (x1 - x0) / 3 + 1))
    v0, v1 = int(max(0, y0 + (y1 - y0) / 3)), int(min(h, y1 - (y1 - y0) / 3 + 1))
    d = frame.depth[v0:v1, u0:u1]
    d = d[d > 0]
    if len(d) == 0:
        return None
    z = float(np.median(d))
    k = frame.intrinsics
    u, v = (x0 + x1) / 2, (y0 + y1) / 2
    cam = np.array([(u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z])
    return frame.pose.transform_points(cam[None])[0]


@dataclass
class Cluster:
    """Detections of one class in several frames that lie at one place: one object."""

    centre: np.ndarray
    """(3,) mean of the detections' points, world metres."""
    extent: float = 0.0
    """Largest size (m) of the object seen in any of its detections."""
    members: list[tuple[int, int, float]] = field(default_factory=list)
    """(frame index, detection index, box area in pixels), largest box first."""

    @property
    def support(self) -> int:
        """Number of frames that detected it."""
        return len({f for f, _, _ in self.members})


def cluster_detections(frames: list[Frame], dets: list[Detections2D], label: str, *,
                       radius: float = 0.4) -> list[Cluster]:
    """Detections labelled ``label`` grouped by 3D position (greedy, largest boxes first), best supported first.

    Two detections are one object when their points are closer than ``radius``
    or half the object's size (a window seen from two sides puts its points
    metres apart).

    A real object is detected in most frames that show it, at one place; a
    detector's false box on some other object rarely repeats there, so support
    (frames per cluster) separates objects from noise.
    """
    found = []
    for i, d in enumerate(dets):
        for j, lab in enumerate(d.labels):
            if lab == label:
                p = box_point(frames[i], d.xyxy[j])
                if p is not None:
                    found.append((float(d.area[j]), i, j, p, box_extent(frames[i], d.xyxy[j], p)))
    found.sort(key=lambda t: -t[0])
    clusters: list[Cluster] = []
    sums: list[np.ndarray] = []
    for area, i, j, p, ext in found:
        gap = [float(np.linalg.norm(p - c.centre)) - max(radius, ext / 2, c.extent / 2) for c in clusters]
        k = int(np.argmin(gap)) if gap else -1
        if k < 0 or gap[k] > 0:
            clusters.append(Cluster(p.copy()))
            sums.append(np.zeros(3))
            k = len(clusters) - 1
        clusters[k].extent = max(clusters[k].extent, ext)
        clusters[k].members.append((i, j, area))
        sums[k] += p
        clusters[k].centre = sums[k] / len(clusters[k].members)
    return sorted(clusters, key=lambda c: -c.support)


def supported(clusters: list[Cluster], min_support: int = 2) -> list[Cluster]:
    """Clusters seen in at least ``min_support`` frames (all of them if none is)."""
    keep = [c for c in clusters if c.support >= min_support]
    return keep or clusters


def _fused(ep: EpisodeContext, frame: Frame, box2d: np.ndarray, phrase: str, pool: list[Frame],
           max_frames: int) -> tuple[np.ndarray, list[Frame]]:
    """The object of ``box2d`` in ``frame``: its cloud fused over the ``pool`` frames that see it."""
    ref = segment_target(ep.perception, frame, box2d)
    if len(ref.points) == 0:
        return ref.points, []
    others = [f for f in pool if f is not frame]
    g = ep.grounder
    ens = proj.fuse_ensemble(
        ref.points, others, ep.perception.detector, ep.perception.segmenter, phrase, max_frames=max_frames,
        min_score=g.score_threshold, max_box_share=g.max_box_fraction, seed=g.seed,
    )
    pts = ens.points if len(ens.points) else ref.points
    return pts, [frame, *(others[i] for i in ens.used)]


def shortlist(clusters: list[Cluster], dets: list[Detections2D], anchors: list[str], *, limit: int,
              per_object: int = 2, excluded: set[int] | None = None) -> list[int]:
    """Memory frame indices to show the VLM: for each remembered look-alike (cluster) its
    ``per_object`` best views - frames that also detect an anchor first, then by box size -
    at most ``limit`` in all (0 = every frame that detected one), in frame order."""
    excluded = excluded or set()
    if limit <= 0:
        return sorted({i for c in clusters for i, _, _ in c.members} - excluded)
    picks: list[int] = []
    for c in clusters:
        ranked = sorted((m for m in c.members if m[0] not in excluded),
                        key=lambda m: (not any(lab in anchors for lab in dets[m[0]].labels), -m[2]))
        for i, _, _ in ranked[:per_object]:
            if i not in picks:
                picks.append(i)
    return sorted(picks[:limit])


def _box_list(points: np.ndarray) -> list[float] | None:
    box = proj.box_of(points)
    return None if box is None else [round(v, 3) for v in box.to_list()]


def find_target(ep: EpisodeContext, analysis: QueryAnalysisAnswer, dets: list[Detections2D],
                clusters: list[Cluster], anchors: list[Remembered], *, retries: int = 1,
                check: bool = True, limit: int = 24) -> tuple[Remembered | None, bool]:
    """The query's target in memory (VLM image choice + box choice + fused cloud) and whether it
    passed the 3D sanity check (``relation.plausible``; re-asked without the rejected image up
    to ``retries`` times). The VLM sees a ``shortlist`` of the frames that detected a
    target-class object (``limit`` 0: all of them)."""
    with_target = sorted({i for c in clusters for i, _, _ in c.members})
    ep.trace.log("preselection", phrase=ep.target_class, kept=[frame_key(ep.memory[i]) for i in with_target],
                 total=len(ep.memory))
    excluded: set[int] = set()
    found: Remembered | None = None
    for _ in range(retries + 1 if check else 1):
        pool = shortlist(clusters, dets, ep.anchor_classes, limit=limit, excluded=excluded)
        if not pool:
            break
        cands = [ep.memory[i] for i in subsample(pool, ep.grounder.max_views)]
        chosen, description = select_image(ep.perception, ep.query, analysis, cands, ep.grounder, ep.trace)
        if chosen is None:
            break
        frame = cands[chosen]
        excluded.add(ep.memory.index(frame))
        mine = dets[ep.memory.index(frame)]
        box2d = choose_box(
            ep.perception, ep.query, ep.target_class, frame, ep.grounder, ep.trace, "memory_box_choice",
            anchor_class=ep.anchor_class, description=description,
            detections=mine.filter(np.array([lab == ep.target_class for lab in mine.labels], bool)),
        )
        if box2d is None:
            continue
        with ep.trace.timed("memory_projection"):
            pts, views = _fused(ep, frame, box2d, ep.target_class, cands, ep.grounder.ensemble - 1)
        if len(pts) == 0:
            continue
        found = Remembered(frame, box2d, pts, views, description)
        # The other remembered look-alikes: clusters that are not part of the chosen object.
        # (Seen in three frames or more: false boxes on a large object can repeat twice.)
        others = [c.centre for c in clusters if c.support >= 3
                  and float(np.min(np.linalg.norm(pts - c.centre, axis=1))) > max(0.3, c.extent / 2)]
        ok = not check or plausible(ep.direction, pts, [a.points for a in anchors], others)
        ep.trace.log("relation_check", frame=frame_key(frame), plausible=ok, checked=check,
                     target=_box_list(pts), anchors=[_box_list(a.points) for a in anchors], rivals=len(others))
        if ok:
            return found, True
    return found, False


def find_anchor(ep: EpisodeContext, name: str, dets: list[Detections2D], *, limit: int = 24) -> Remembered | None:
    """The anchor of class ``name`` in memory.

    The VLM names the memory images that show it best (MCG's unverifiable
    retrieval question, over a ``shortlist`` of the frames where its class was
    detected); of the
    class's detection clusters, the one with most detections in those images
    wins (ties: support), segmented where it is detected largest among them
    and fused over its other views. A detector's false boxes rarely repeat on
    one object, and the VLM does not name images that lack the anchor.
    """
    clusters = cluster_detections(ep.memory, dets, name)
    with_class = shortlist(clusters, dets, [ep.target_class], limit=limit)
    if not with_class:
        return None
    cands = [ep.memory[i] for i in subsample(with_class, ep.grounder.max_views)]
    q = UnverifiableRetrieval(images=cands, image_ids=ids_of(cands), query=ep.query,
                              target_class=ep.target_class, anchor_class=name)
    ans = ep.ask(q, "anchor_retrieval")
    named = [frame_by_id(q, i) for i in (ans.anchor_image_ids if ans.valid else [])]
    shown = {ep.memory.index(f) for f in named if f is not None}
    votes = [(sum(i in shown for i, _, _ in c.members), c.support, k) for k, c in enumerate(clusters)]
    best_votes, _, k = max(votes)
    ep.trace.log("anchor_retrieval", anchor_class=name, images=[frame_key(f) for f in named if f is not None],
                 clusters=len(clusters), votes=best_votes)
    if best_votes == 0:
        return None
    best = clusters[k]
    i, j, _ = next(m for m in best.members if m[0] in shown)
    frame = ep.memory[i]
    pool = [ep.memory[f] for f, _, _ in best.members]
    with ep.trace.timed("memory_projection"):
        pts, views = _fused(ep, frame, dets[i].xyxy[j], name, pool, 3)
    if len(pts) == 0:
        return None
    return Remembered(frame, dets[i].xyxy[j], pts, views)


def recall(ep: EpisodeContext, analysis: QueryAnalysisAnswer, *, check: bool = True, retries: int = 1,
           limit: int = 24) -> MemoryView:
    """Everything memory says about the query (see the module docstring)."""
    phrases = list(dict.fromkeys([ep.target_class, *ep.anchor_classes]))
    with ep.trace.timed("memory_preselection"):
        dets = detect_views(ep.perception, ep.memory, [p for p in phrases if p], ep.grounder, ep.trace)
    view = MemoryView(dets)
    targets = supported(cluster_detections(ep.memory, dets, ep.target_class))
    view.target_instances = len(targets)
    if targets:
        i, _, _ = max((m for c in targets for m in c.members), key=lambda m: m[2])
        view.clearest = ep.memory[i]
    for name in ep.anchor_classes[: 2 if ep.direction == "between" else 1]:
        a = find_anchor(ep, name, dets, limit=limit)
        if a is not None:
            view.anchors.append(a)
    view.target, view.plausible = find_target(ep, analysis, dets, targets, view.anchors, retries=retries,
                                              check=check, limit=limit)
    ep.trace.log(
        "memory", target=None if view.target is None else frame_key(view.target.frame),
        target_views=0 if view.target is None else len(view.target.views),
        anchors=[frame_key(a.frame) for a in view.anchors], target_instances=view.target_instances,
    )
    return view


def verification_frame(ep: EpisodeContext, view: MemoryView, here, *, seconds_per_view: float = 20.0) -> Frame | None:
    """The memory frame that shows the target and the anchors best, per second of motion from ``here``."""
    if view.target is None:
        return None
    best, best_score = None, -np.inf
    for f in ep.memory:
        t = proj.visible_share(view.target.points, f)
        if t < 0.3:
            continue
        score = t + sum(min(1.0, 2 * proj.visible_share(a.points, f)) for a in view.anchors)
        score -= motion_seconds(here, f.pose) / seconds_per_view
        if score > best_score:
            best, best_score = f, score
    return best
