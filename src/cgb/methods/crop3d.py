"""Memory-cropped 3D grounding: the paper's adaptation of a 3D grounder (3D-VisTA).

The paper locates the anchor with memory, goes there, takes one 360-degree scan
(C_a = 18), crops the current observations to 2 m around the anchor and lets a
3D grounder choose among the ground-truth boxes inside the crop. Methods here
never read ground truth, so our candidates are the *perceived* objects of the
scan: every detection of the target and anchor classes in the 18 views,
segmented, back-projected and merged across views by label and 3D proximity.
Under the oracle perception these are the visible parts of the true objects,
which plays the role of the paper's ground-truth boxes (an upper-bound
reference, not a learned grounder).

The 3D grounder is pluggable (``grounder3d="module:function"`` with signature
``f(relation, candidates: dict[int, ndarray], anchors: list[ndarray]) -> int |
None``); the default applies the benchmark's relation predicates
(``cgb.benchmark.relations.resolve``) to the candidate clouds.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from cgb.benchmark.record import RELATION_PHRASES
from cgb.benchmark.relations import resolve
from cgb.frame import Frame
from cgb.loading import LoadError, load_object
from cgb.methods import projection as proj
from cgb.methods.base import Prediction, Trace
from cgb.methods.baselines import central_rotation_poses
from cgb.methods.grounder import (
    GrounderConfig,
    analyse_query,
    detect_class,
    preselect_views,
    segment_target,
)
from cgb.perception.base import Perception
from cgb.perception.questions import UnverifiableRetrieval, ask_with_feedback

if TYPE_CHECKING:
    from cgb.env.environment import GroundingEnv

CROP_RADIUS = 2.0
MERGE_DISTANCE = 0.3


def relation_from_phrase(phrase: str) -> str | None:
    """Fine relation name for a relation phrase (longest matching phrase wins)."""
    p = " ".join(phrase.lower().split())
    best, best_len = None, 0
    for rel, words in RELATION_PHRASES.items():
        for w in words:
            if w in p and len(w) > best_len:
                best, best_len = rel, len(w)
    return best


def merge_instances(clouds: list[np.ndarray], distance: float = MERGE_DISTANCE) -> list[np.ndarray]:
    """Greedy merge of per-view clouds whose centroids are within ``distance`` metres."""
    merged: list[list[np.ndarray]] = []
    centres: list[np.ndarray] = []
    for c in clouds:
        if len(c) == 0:
            continue
        m = c.mean(axis=0)
        j = next((i for i, k in enumerate(centres) if np.linalg.norm(k - m) < distance), None)
        if j is None:
            merged.append([c])
            centres.append(m)
        else:
            merged[j].append(c)
            centres[j] = np.concatenate(merged[j]).mean(axis=0)
    return [np.concatenate(g) for g in merged]


def _default_grounder(relation: str, candidates: dict[int, np.ndarray], anchors: list[np.ndarray]) -> int | None:
    return resolve(relation, candidates, anchors)


def _load_callable(spec: str) -> Callable[..., int | None]:
    try:
        return load_object(spec)
    except LoadError as e:
        raise ValueError(f"grounder3d: {e}") from e


class MemoryCropped3DGrounding:
    """crop3d (Method protocol)."""

    name = "crop3d"

    def __init__(self, perception: Perception, grounder3d: str | None = None, **options: Any) -> None:
        self.perception = perception
        self.cfg = GrounderConfig(**options)
        self.grounder3d = _load_callable(grounder3d) if grounder3d else _default_grounder

    def _objects(self, frames: list[Frame], phrase: str, trace: Trace) -> list[np.ndarray]:
        clouds = []
        for f in frames:
            for box in detect_class(self.perception, f, phrase, self.cfg).xyxy:
                pts = segment_target(self.perception, f, box).points
                if len(pts):
                    clouds.append(proj.clean_cloud(pts, seed=self.cfg.seed))
        return merge_instances(clouds)

    def run(self, env: GroundingEnv) -> Prediction:
        trace = Trace()
        analysis = analyse_query(self.perception, env.query, trace)
        if analysis is None or not analysis.anchor_classes:
            return Prediction(None, trace)
        relation = relation_from_phrase(analysis.relation) or "closest"
        anchor_class = analysis.anchor_classes[0]
        memory = [env.memory[i] for i in range(len(env.memory))]
        keep = preselect_views(self.perception, memory, anchor_class, self.cfg, trace, "memory_preselection")
        cands = [memory[i] for i in keep] or memory
        q = UnverifiableRetrieval(
            images=cands, image_ids=[f.frame_id for f in cands], query=env.query,
            target_class=analysis.target_class, anchor_class=anchor_class,
        )
        ans = ask_with_feedback(self.perception.vlm, q, self.cfg.max_tries)
        trace.add_usage(ans)
        ids = ans.anchor_image_ids if ans.valid else []
        anchor_mem = next((f for f in cands if ids and f.frame_id == ids[0]), None)
        trace.log("retrieval", anchor_image_ids=ids)
        start = anchor_mem.pose if anchor_mem is not None else env.start_pose
        with trace.timed("observe"):
            frames = [env.observe(p) for p in central_rotation_poses(start)]
        with trace.timed("objects"):
            targets = self._objects(frames, analysis.target_class, trace)
            anchors_by_class = [self._objects(frames, a, trace) for a in analysis.anchor_classes[:2]]
        if not targets:
            trace.log("crop3d", candidates=0)
            return Prediction(None, trace)
        centre = start.position if not anchors_by_class[0] else None
        anchors = []
        for group in anchors_by_class:
            if group:  # the anchor nearest the scan position
                anchors.append(min(group, key=lambda c: float(np.linalg.norm(c.mean(0)[:2] - start.position[:2]))))
        if anchors:
            centre = anchors[0].mean(axis=0)
        inside = {
            i: c for i, c in enumerate(targets)
            if np.linalg.norm(c.mean(axis=0)[:2] - np.asarray(centre)[:2]) <= CROP_RADIUS
        } or dict(enumerate(targets))
        # "between" with only one anchor seen cannot be grounded by the relation
        enough = len(anchors) >= (2 if relation == "between" else 1)
        choice = self.grounder3d(relation, inside, anchors) if enough else None
        if choice is None:  # unresolved: the candidate nearest the anchor / scan centre
            choice = min(inside, key=lambda i: float(np.linalg.norm(inside[i].mean(0) - np.asarray(centre))))
        box = proj.box_of(inside[choice])
        trace.log("crop3d", relation=relation, candidates=len(inside), anchors=len(anchors),
                  box=None if box is None else box.to_list())
        return Prediction(box, trace)
