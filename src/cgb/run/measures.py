"""The measures of one episode, from numbers and the evaluator's truth, never from a method's objects.

Scoring: ``answer_box(prediction, submitted)`` checks what ``Method.run``
returned and gives the box to score: a fresh ``Box3D`` built from the centre
and size of the prediction's box (else of the box given to ``env.submit``), or
None for no answer. ``iou_of(box, gt)`` is its IoU with the ground truth,
checked to be a finite number in [0, 1]. Anything a method returns that cannot
be scored (not a ``Prediction``, a box that is not a ``Box3D``, non-finite
numbers, a negative size) raises ``InvalidAnswer``, which fails the sample
with that reason. A box with a zero side is an answer with no volume: it
scores IoU 0.

Module outcomes (``diagnose``): the method never sees ground truth; its trace
names the frames it chose (``"<scan>/<frame>"`` keys, see
``cgb.methods.base.frame_key``). The evaluator looks those frames up again
(``frame_lookup``: memory frames from the store, observations from the
episode) and checks with their instance images whether each module did its
job, with the paper's definitions (appendix, "Success rate"):

* ``query_analysis`` (QAS): target class and anchor classes equal the
  sample's (after the benchmark's category merge);
* ``classification`` (QCS): the verifiable flag equals the relation's;
* ``view_preselection`` (VP): the views the final target-image choice was
  made among include one showing the target. For MCG these are the views of
  the scan (SRAS, OSS, fallback) the chosen image belongs to, or, when the
  target image is a revisit of a remembered view, the memory frames the
  retrieval chose from; for VLM-Grounder-style methods, the frames kept by
  view pre-selection; an explicit ``candidates`` list in the choosing event
  overrides both;
* ``image_choice`` (VCI): the chosen target image shows the target;
* ``detection`` (OD): a detection box in the target image lies on the target
  (``box_object``: of the objects in the box, the one whose mask box it
  overlaps best, at 2D IoU >= 0.3);
* ``box_choice`` (SRI): the chosen box lies on the target;
* ``projection`` (MP): the final box has 3D IoU >= 0.25.

A module that did not run is ``None``. Their rates over many episodes are the
report's (``cgb.report.diagnostics.module_table``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from cgb.benchmark.record import Sample
from cgb.env.cost import trajectory_cost
from cgb.env.environment import GroundingEnv
from cgb.frame import Frame
from cgb.geometry import Box3D, InvalidBox, iou_3d, scored_box
from cgb.methods.base import Prediction, Trace
from cgb.perception.questions import Usage
from cgb.run.episode import Evaluation
from cgb.scenes import categories
from cgb.truth import with_truth

THRESHOLDS = (0.25, 0.5)
"""The IoU a hit needs: Acc@0.25 and Acc@0.5 (as ScanRefer, ReferIt3D and VLM-Grounder score)."""

#: Per-episode module outcomes, in pipeline order.
MODULES = (
    "query_analysis", "classification", "view_preselection", "image_choice", "detection", "box_choice",
    "projection",
)
#: A frame "shows" an object when at least this share of its pixels are the object.
MIN_VISIBLE = 0.001
#: A box lies on the object whose mask box it overlaps best, with at least this 2D IoU.
MIN_BOX_IOU = 0.3
#: Observation batches that are a choice's candidate views (MCG's scans).
_SCANS = ("sras", "oss_target", "oss_anchor", "fallback", "no_memory")



class InvalidAnswer(ValueError):
    """What a method returned cannot be scored (the message says what and why)."""


def answer_box(prediction: Any, submitted: Box3D | None = None) -> Box3D | None:
    """The box to score: the prediction's box, else the submitted one, as a fresh ``Box3D``."""
    if not isinstance(prediction, Prediction):
        kind = type(prediction)
        raise InvalidAnswer(f"the method returned a {kind.__module__}.{kind.__qualname__}, "
                            "not a cgb.methods.base.Prediction")
    if not isinstance(prediction.trace, Trace):
        raise InvalidAnswer(f"the prediction's trace is a {type(prediction.trace).__qualname__}, "
                            "not a cgb.methods.base.Trace")
    try:
        return scored_box(prediction.box if prediction.box is not None else submitted)
    except InvalidBox as e:
        raise InvalidAnswer(str(e)) from None


def iou_of(box: Box3D | None, gt: Box3D) -> float:
    """IoU of a scored box (None: 0) with the ground-truth box; a finite number in [0, 1]."""
    if box is None:
        return 0.0
    iou = iou_3d(scored_box(box), scored_box(gt))  # type: ignore[arg-type]
    if not (math.isfinite(iou) and 0.0 <= iou <= 1.0):
        raise InvalidAnswer(f"IoU {iou} of box {box.to_list()} is not a number in [0, 1]")
    return iou


def hits(iou: float) -> dict[str, bool]:
    """``acc25`` / ``acc50``: whether ``iou`` reaches each threshold."""
    return {"acc25": iou >= THRESHOLDS[0], "acc50": iou >= THRESHOLDS[1]}


def usage_measures(u: Usage) -> dict[str, Any]:
    """The VLM calls, tokens and USD of an episode, as row fields."""
    return {"vlm_calls": u.calls, "prompt_tokens": u.prompt_tokens, "completion_tokens": u.completion_tokens,
            "cost_usd": u.cost_usd}


def measure_costs(env: GroundingEnv | None) -> dict[str, Any]:
    """Actions, translation and rotation seconds (``trans3d_s``: translation on 3D distance, the
    authors' code variant) and the trajectory (start pose first, 4x4 row-major) of an episode;
    zero for an episode that never opened (``env`` None)."""
    if env is None:
        return {"actions": 0, "trans_s": 0.0, "rot_s": 0.0, "total_s": 0.0, "trans3d_s": 0.0, "trajectory": []}
    traj = env.trajectory
    return {**env.cost.to_dict(), "trans3d_s": trajectory_cost(traj[0], traj[1:], horizontal=False).trans_s,
            "trajectory": [p.to_list() for p in traj]}


def measure_answer(env: GroundingEnv, ev: Evaluation, prediction: Any) -> dict[str, Any]:
    """The predicted box, its IoU, the trace, the module outcomes and the VLM usage of an episode's answer.

    The usage is what the method's trace counted plus what the backend was billed for replies that
    never became an answer. ``InvalidAnswer`` when the answer cannot be scored (``answer_box``).
    """
    box = answer_box(prediction, env.submitted)  # a fresh Box3D of the numbers
    out: dict[str, Any] = {"pred_box": None if box is None else box.to_list(), "iou": iou_of(box, ev.sample.gt_box),
                           "trace": prediction.trace.to_dict(),
                           **usage_measures(prediction.trace.usage + ev.meter.unanswered())}
    if info := ev.meter.info():
        out["trace"]["vlm"] = info  # e.g. {"response_formats": {"json_object": 2}, "format_note": ...}
    out["modules"] = module_outcomes(ev.sample, out["trace"], out["iou"], env, ev.memory)
    return out


def module_outcomes(sample: Sample, trace: dict[str, Any], iou: float, env: GroundingEnv,
                    memory: Callable[[], Any]) -> dict[str, Any]:
    """``diagnose`` of a finished episode; ``{"error": ...}`` instead of failing the sample."""
    try:
        return diagnose(sample, trace, frame_lookup(sample, env, memory), iou)
    except Exception as e:  # diagnostics must never fail a finished sample
        return {"error": f"{type(e).__name__}: {e}"}


def frame_lookup(sample: Sample, env: GroundingEnv, memory: Any) -> Any:
    """Resolve a trace frame key (``"<scan>/<frame_id>"``) to the episode's frame, with truth.

    Observations are numbered by their index in the episode; memory frames by
    their stored frame id. Evaluator-side only: this is how ground truth meets
    the method's trace without the method ever seeing it.
    """
    obs = env.observations

    def lookup(key: str) -> Any:
        scan, _, idx = str(key).rpartition("/")
        try:
            i = int(idx)
        except ValueError:
            return None
        if scan == sample.current_scan:
            return with_truth(obs[i]) if 0 <= i < len(obs) else None
        if scan == sample.previous_scan:
            store = memory()
            try:
                return store[store.frame_ids.index(i)]
            except ValueError:
                return None
        return None

    return lookup


def _category(name: str) -> str:
    label = " ".join(str(name).lower().replace("_", " ").split())
    return categories.lookup(label) or label


def same_class(a: str, b: str) -> bool:
    """Two class names denote one category of the benchmark's merge (or are the same words)."""
    return bool(str(a).strip()) and _category(a) == _category(b)


def shows(frame: Frame | None, object_id: int) -> bool | None:
    if frame is None or frame.truth is None:
        return None
    return bool((frame.truth == object_id).mean() >= MIN_VISIBLE)


def box_object(frame: Frame, box: list[float], min_iou: float = MIN_BOX_IOU) -> int:
    """The object an xyxy box lies on: among the instances with pixels inside it, the one whose
    mask box overlaps it best (2D IoU, at least ``min_iou``); 0 if none.

    A box's most frequent id is not enough: a chair's box holds more of the wall behind it
    than of the chair.
    """
    truth = frame.truth
    if truth is None:
        return 0
    h, w = frame.shape
    x0, y0 = max(0, int(np.floor(box[0]))), max(0, int(np.floor(box[1])))
    x1, y1 = min(w, int(np.ceil(box[2])) + 1), min(h, int(np.ceil(box[3])) + 1)
    inside = np.unique(truth[y0:y1, x0:x1])
    best, best_iou = 0, min_iou
    for oid in (int(i) for i in inside if i > 0):
        vs, us = np.nonzero(truth == oid)
        mb = (us.min(), vs.min(), us.max(), vs.max())
        iw = min(mb[2], box[2]) - max(mb[0], box[0])
        ih = min(mb[3], box[3]) - max(mb[1], box[1])
        inter = max(0.0, iw) * max(0.0, ih)
        union = (mb[2] - mb[0]) * (mb[3] - mb[1]) + (box[2] - box[0]) * (box[3] - box[1]) - inter
        iou = inter / union if union > 0 else 0.0
        if iou >= best_iou:
            best, best_iou = oid, iou
    return best


def _first(events: list[dict[str, Any]], module: str) -> dict[str, Any] | None:
    return next((e for e in events if e.get("module") == module), None)


def _last(events: list[dict[str, Any]], module: str) -> dict[str, Any] | None:
    return next((e for e in reversed(events) if e.get("module") == module), None)


def _batches(events: list[dict[str, Any]], scan: str) -> list[tuple[str, list[str]]]:
    """Observation batches of an episode in order: (purpose, frame keys of S_c observations)."""
    out, n = [], 0
    for e in events:
        if e.get("module") == "observe":
            count = int(e.get("count", 0))
            out.append((str(e.get("purpose", "")), [f"{scan}/{i}" for i in range(n, n + count)]))
            n += count
    return out


def candidate_views(sample: Sample, events: list[dict[str, Any]], chosen: dict[str, Any]) -> list[str] | None:
    """Frame keys the final target-image choice was made among (see the module docstring)."""
    if chosen.get("candidates"):
        return [str(k) for k in chosen["candidates"]]
    if chosen.get("module") == "image_selection":
        pre = _last(events, "preselection")
        return None if pre is None else list(pre.get("kept", []))
    batches = _batches(events, sample.current_scan)
    key = chosen.get("frame")
    batch = next((b for b in batches if key in b[1]), None) if key else None
    if batch is None:  # nothing chosen: the last scan the VLM chose from
        batch = next((b for b in reversed(batches) if b[0] in _SCANS), None)
    if batch is None:
        return None
    if batch[0].startswith("revisit"):  # the target image is a remembered view, revisited
        mem = _last(events, "memory_preselection")
        return None if mem is None else list(mem.get("kept", []))
    return batch[1]


def diagnose(
    sample: Sample, trace: dict[str, Any], lookup: Callable[[str], Frame | None], iou: float
) -> dict[str, bool | None]:
    """Success (True/False) or not-run (None) of each module for one episode."""
    ev = trace.get("events", [])
    out: dict[str, bool | None] = dict.fromkeys(MODULES)
    qa = _first(ev, "query_analysis")
    if qa is not None:
        anchors = [str(a) for a in qa.get("anchor_classes", [])]
        out["query_analysis"] = same_class(qa.get("target_class", ""), sample.target_label) and sorted(
            map(_category, anchors)) == sorted(map(_category, sample.anchor_labels))
    cl = _first(ev, "classification")
    if cl is not None:
        out["classification"] = bool(cl.get("verifiable")) == sample.verifiable
    chosen = _last(ev, "target_image") or _last(ev, "image_selection")
    if chosen is not None:
        views = candidate_views(sample, ev, chosen)
        if views is not None:
            out["view_preselection"] = any(shows(lookup(k), sample.target_id) for k in views)
        key = chosen.get("frame")
        out["image_choice"] = bool(key) and bool(shows(lookup(key), sample.target_id))
    bc = _last(ev, "box_choice")
    if bc is not None and bc.get("frame"):
        frame = lookup(bc["frame"])
        if frame is not None and frame.truth is not None:
            boxes = bc.get("boxes", [])
            out["detection"] = any(box_object(frame, b) == sample.target_id for b in boxes)
            out["box_choice"] = bc.get("box") is not None and box_object(frame, bc["box"]) == sample.target_id
    if out["image_choice"] is not None or bc is not None or _last(ev, "projection") is not None:
        out["projection"] = iou >= 0.25
    return out
