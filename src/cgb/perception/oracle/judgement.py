"""The oracle's judgement: which object a query means, from the images it is shown.

The oracle judges a relation only inside one image, between objects that
image shows recognisably (``evidence.Seen.recognisable`` at the scale the
image is shown): a viewer cannot measure a distance between an object in one
image and an anchor in another. Its own rules, on each candidate's and
anchor's visible surface (back-projected from the image's depth) and masks:

- ``closest`` / ``farthest``: d = the smallest distance between the two
  visible surfaces; the candidate with the smallest / largest d.
- ``above`` / ``below``: the candidate's lowest visible point is more than
  ``GAP_M`` above the anchor's highest (below: its highest more than
  ``GAP_M`` under the anchor's lowest), and their top-view footprints (boxes of
  the visible surfaces) overlap or come within ``FOOTPRINT_SLACK_M``.
- ``supported_by`` (on): the masks touch in the image at a similar depth
  (``FrameEvidence.touches``), the candidate's lowest visible point is within
  ``CONTACT_M`` of the anchor's highest, and at least ``MIN_COVER`` of the
  candidate's footprint lies over the anchor's. ``supporting``: the same with
  the roles swapped.
- ``between``: in the top view, the candidate's centre projects onto the
  segment between the two anchors' centres at 10-90% of its length and lies
  within 0.35 of that length from it.

Each rule gives a score in metres (how far inside the rule the candidate is;
> 0 = satisfied); ``closest`` scores -d and ``farthest`` d, whose best is
satisfied. Over the frames of a question, observations of the target class
are associated *by place*: the same class with the centres of their visible
surfaces within half the smaller visible extent plus 5 cm (at most
``SAME_PLACE_M``) is taken to be one object, as a viewer matches the views of
a room; never by instance id. An object's score is its best one
(for closest / farthest, its smallest d over the images). The answer is the
best-scoring object, shown by its best view (visible fraction x size); the
*margin* is its score minus the runner-up object's (None when no other
target-class object was judged). Without a satisfied object (anchor never
seen with a candidate, or no candidate fits) the oracle still names the most
visible target-class object, with ``found=False``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from cgb.frame import Frame
from cgb.perception.oracle.evidence import FrameEvidence, Seen, frame_evidence, shown_scale
from cgb.perception.query import normalize_category

GAP_M = 0.03
"""Above / below: the smallest vertical clearance between the two visible surfaces."""
FOOTPRINT_SLACK_M = 0.10
"""Above / below: footprints may miss each other by this much."""
CONTACT_M = 0.10
"""Support: the resting object's bottom lies within this of the support's top."""
MIN_COVER = 0.3
"""Support: share of the resting object's footprint over the support's footprint."""
SAME_PLACE_M = 0.30
"""Observations of one class never farther apart than this are one object (``same_place``)."""
MAX_POINTS = 1500
"""Points per surface used for distances (evenly subsampled)."""
ABSOLUTE = frozenset({"above", "below", "supported_by", "supporting", "between"})


@dataclass(frozen=True)
class Observation:
    """One object as one image of the question shows it."""

    frame: int
    """Index into the question's frames."""
    seen: Seen
    category: str
    scale: float
    """Pixels of the image as shown per frame pixel."""

    @property
    def quality(self) -> float:
        """How well the image shows it: visible fraction x size as shown (ties: earlier frame)."""
        return self.seen.visible_fraction * self.seen.size_px(self.scale)

    @property
    def centre(self) -> np.ndarray | None:
        """(3,) centre of the visible surface, metres (None without depth)."""
        pts = self.seen.points
        return None if len(pts) == 0 else pts.mean(axis=0)

    @property
    def extent(self) -> float:
        """Largest side of the visible surface's box (3rd-97th percentiles), metres."""
        pts = self.seen.points
        if len(pts) < 2:
            return 0.0
        lo, hi = np.percentile(pts, [3, 97], axis=0)
        return float(np.max(hi - lo))


class Views:
    """The frames of one question as shown to the VLM, with what each shows recognisably."""

    def __init__(self, frames: list[Frame], labels: dict[str, dict[int, str]], *, detail: str = "high",
                 scale: float | None = None) -> None:
        self.frames = list(frames)
        self.evidence: list[FrameEvidence] = [frame_evidence(f) for f in self.frames]
        self.scales = [
            scale if scale is not None else shown_scale(f.shape, len(self.frames), detail) for f in self.frames
        ]
        self._labels = labels
        for i, ev in enumerate(self.evidence):
            if ev.scan_id not in labels:
                raise ValueError(
                    f"oracle perception: no labels for scan {ev.scan_id!r} (frame {self.frames[i].frame_id}); "
                    f"the label map has {sorted(labels)[:5]}"
                )

    def __len__(self) -> int:
        return len(self.frames)

    def category(self, frame: int, obj_id: int) -> str | None:
        return self._labels[self.evidence[frame].scan_id].get(obj_id)

    def of_class(self, frame: int, name: str) -> list[Observation]:
        """Recognisable objects of category ``name`` in one frame, best shown first."""
        n = normalize_category(name)
        out = []
        for obj_id, seen in self.evidence[frame].seen.items():
            cat = self.category(frame, obj_id)
            if n and cat is not None and normalize_category(cat) == n and seen.recognisable(self.scales[frame]):
                out.append(Observation(frame, seen, cat, self.scales[frame]))
        return sorted(out, key=lambda o: (-o.quality, o.seen.obj_id))

    def best_of_class(self, name: str) -> Observation | None:
        """The best-shown object of category ``name`` over all frames."""
        obs = [o for i in range(len(self)) for o in self.of_class(i, name)[:1]]
        return max(obs, key=lambda o: (o.quality, -o.frame)) if obs else None

    def frames_by_class(self, name: str) -> list[Observation]:
        """Per frame showing category ``name``: its best-shown object, best frames first."""
        obs = [o for i in range(len(self)) for o in self.of_class(i, name)[:1]]
        return sorted(obs, key=lambda o: (-o.quality, o.frame))


def _sub(points: np.ndarray) -> np.ndarray:
    if len(points) <= MAX_POINTS:
        return points
    return points[np.linspace(0, len(points) - 1, MAX_POINTS).astype(int)]


def surface_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Smallest distance between two (N, 3) point sets, metres (inf if one is empty)."""
    if len(a) == 0 or len(b) == 0:
        return float("inf")
    d, _ = cKDTree(_sub(b)).query(_sub(a), k=1)
    return float(np.min(d))


def _z_range(p: np.ndarray) -> tuple[float, float]:
    lo, hi = np.percentile(p[:, 2], [3, 97])
    return float(lo), float(hi)


def _footprint(p: np.ndarray) -> np.ndarray:
    """(2, 2) [[x0, y0], [x1, y1]] box of the top view of a surface (3-97 percentiles)."""
    return np.percentile(p[:, :2], [3, 97], axis=0)


def _overlap_m(a: np.ndarray, b: np.ndarray) -> float:
    """How far two footprint boxes overlap (metres; negative = the gap between them)."""
    return float(np.min(np.minimum(a[1], b[1]) - np.maximum(a[0], b[0])))


def _cover(points: np.ndarray, outer: np.ndarray, tol: float = 0.02) -> float:
    """Share of a surface's points whose top-view position lies inside the footprint ``outer``."""
    xy = points[:, :2]
    inside = np.all((xy >= outer[0] - tol) & (xy <= outer[1] + tol), axis=1)
    return float(inside.mean())


def relation_score(relation: str, cand: Seen, anchors: list[Seen], fe: FrameEvidence) -> float:
    """How well ``cand`` fits ``relation`` to ``anchors`` in one image, metres (> 0 = fits)."""
    c = cand.points
    if len(c) < 3 or any(len(a.points) < 3 for a in anchors):
        return -np.inf
    a = anchors[0].points
    if relation in ("closest", "farthest"):
        d = surface_distance(c, a)
        return -d if relation == "closest" else d
    if relation in ("above", "below"):
        (clo, chi), (alo, ahi) = _z_range(c), _z_range(a)
        gap = clo - ahi if relation == "above" else alo - chi
        return min(gap - GAP_M, _overlap_m(_footprint(c), _footprint(a)) + FOOTPRINT_SLACK_M)
    if relation in ("supported_by", "supporting"):
        top, bottom = (cand, anchors[0]) if relation == "supported_by" else (anchors[0], cand)
        if not fe.touches(top.obj_id, bottom.obj_id):
            return -1.0
        (tlo, _), (_, bhi) = _z_range(top.points), _z_range(bottom.points)
        cover = _cover(top.points, _footprint(bottom.points))
        return min(CONTACT_M - abs(tlo - bhi), cover - MIN_COVER)
    if relation == "between":
        if len(anchors) < 2:
            return -np.inf
        pa, pb, pc = (s.points[:, :2].mean(axis=0) for s in (anchors[0], anchors[1], cand))
        ab = pb - pa
        length = float(np.linalg.norm(ab))
        if length < 1e-3:
            return -np.inf
        t = float(np.dot(pc - pa, ab) / length**2)
        perp = abs(float(ab[0] * (pc - pa)[1] - ab[1] * (pc - pa)[0])) / length
        return min((t - 0.1) * length, (0.9 - t) * length, 0.35 * length - perp)
    raise ValueError(f"oracle judgement: unknown relation {relation!r}")


@dataclass
class Judged:
    """One object judged against the query over the frames of a question."""

    observations: list[Observation]
    """Its judged observations, best score first."""
    score: float
    """Its score (metres; > 0 satisfies an absolute relation)."""

    @property
    def best_view(self) -> Observation:
        return max(self.observations, key=lambda o: (o.quality, -o.frame))


@dataclass
class Choice:
    """The oracle's reading of which object (and image) a query means."""

    view: Observation | None
    """The image and object it names (None: nothing of the target class is recognisable)."""
    found: bool = False
    """True when the relation was judged and an object satisfies it."""
    margin_m: float | None = None
    """Score of the answer minus the runner-up object's (None: no competitor judged)."""
    ranked: list[Judged] = field(default_factory=list)
    """Judged objects, best first."""
    reason: str = ""


def same_place(a: Observation, b: Observation) -> bool:
    """Two observations of one class show one object: their surface centres are closer than
    half the smaller visible extent plus 5 cm (at most ``SAME_PLACE_M``)."""
    ca, cb = a.centre, b.centre
    if ca is None or cb is None or a.seen.obj_id == 0:
        return False
    limit = min(SAME_PLACE_M, 0.05 + 0.5 * min(a.extent, b.extent))
    return float(np.linalg.norm(ca - cb)) <= limit


def _associate(obs: list[tuple[Observation, float]]) -> list[list[tuple[Observation, float]]]:
    """Group observations of one class by place (``same_place`` with a group's first member)."""
    groups: list[list[tuple[Observation, float]]] = []
    for o, s in sorted(obs, key=lambda x: -x[1]):
        for members in groups:
            if same_place(members[0][0], o):
                members.append((o, s))
                break
        else:
            groups.append([(o, s)])
    return groups


def judge(views: Views, relation: str | None, target: str, anchors: list[str]) -> Choice:
    """Which target-class object ``relation`` to ``anchors`` picks out in ``views`` (see module doc)."""
    need = 2 if relation == "between" else 1
    scored: list[tuple[Observation, float]] = []
    anchors_seen = False
    if relation and len(anchors) >= need:
        for i in range(len(views)):
            anchor_obs = []
            for name in anchors[:need]:
                found = views.of_class(i, name)
                if found:
                    anchor_obs.append(found[0].seen)
            cands = [o for o in views.of_class(i, target) if o.seen.obj_id not in {a.obj_id for a in anchor_obs}]
            if len(anchor_obs) < need or not cands:
                continue
            anchors_seen = True
            fe = views.evidence[i]
            scored += [(o, relation_score(relation, o.seen, anchor_obs, fe)) for o in cands]
    scored = [(o, s) for o, s in scored if np.isfinite(s)]
    # An object's score is its best; for farthest, its smallest distance over the images (a
    # partial view overstates the distance, never understates it).
    agg = min if relation == "farthest" else max
    ranked = [Judged([o for o, _ in g], agg(s for _, s in g)) for g in _associate(scored)]
    ranked.sort(key=lambda j: (-j.score, j.best_view.frame))
    if ranked and (relation not in ABSOLUTE or ranked[0].score > 0):
        margin = ranked[0].score - ranked[1].score if len(ranked) > 1 else None
        return Choice(ranked[0].best_view, True, margin, ranked, "the target-class object that fits the relation")
    best = views.best_of_class(target)
    if best is None:
        return Choice(None, False, None, ranked, "no object of the target class is recognisable")
    why = ("no recognisable object fits the relation unambiguously; best guess: the best-shown one"
           if anchors_seen else "the anchor is not seen with the target class; best guess: the best-shown one")
    return Choice(best, False, None, ranked, why)
