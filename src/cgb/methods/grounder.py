"""The VLM-Grounder core: from a set of RGB-D frames and a query to a 3D box.

Pipeline (Xu et al., VLM-Grounder; the baselines and MCG reuse its pieces):
query analysis -> view pre-selection (frames where the detector finds the
target class, labels confirmed by the category judge) -> stitched image
selection by the VLM (re-asked with feedback on invalid ids, at most 3 tries)
-> detection in the chosen image and box choice by the VLM on an annotated image
(skipped with a single box) -> SAM mask (eroded, 2 largest components) ->
denoised back-projection -> an ensemble over up to 7 frames that see the same
object -> axis-aligned box of the fused, cleaned cloud.

Every step uses only the frames it is given and the ``Perception`` bundle; the
trace records what each step decided so the evaluator can score modules.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from cgb.env.preview import preview
from cgb.frame import Frame
from cgb.geometry import Box3D
from cgb.methods import projection as proj
from cgb.methods.base import Trace, frame_key
from cgb.perception.base import Perception
from cgb.perception.detections import Detections2D
from cgb.perception.questions import (
    BoxChoice,
    CategoryJudge,
    ImageSelection,
    QueryAnalysis,
    QueryAnalysisAnswer,
    ask_with_feedback,
)


@dataclass
class GrounderConfig:
    """Settings of the VLM-Grounder pipeline."""

    score_threshold: float = 0.25
    """Detections below this confidence are ignored."""
    max_box_fraction: float = 0.75
    """Detections covering more than this share of the image are dropped (whole-image boxes)."""
    max_tries: int = 3
    """VLM re-asks with feedback on invalid answers."""
    ensemble: int = 7
    """Frames fused with the chosen one (VLM-Grounder's N = 7)."""
    preselect: bool = True
    """Keep only frames where the detector finds the target class."""
    max_views: int = 162
    """Most frames shown to the VLM at once (VLM-Grounder's largest grid); evenly subsampled beyond."""
    seed: int = 0
    """Seed of the point-cloud downsampling."""


def split_grounder_options(options: dict) -> tuple[dict, GrounderConfig]:
    """(the other options, a ``GrounderConfig`` of the ones naming its fields), for methods whose
    config holds a ``grounder`` next to its own fields."""
    keys = {f.name for f in fields(GrounderConfig)}
    rest = {k: v for k, v in options.items() if k not in keys}
    return rest, GrounderConfig(**{k: v for k, v in options.items() if k in keys})


@dataclass
class TargetView:
    """A target located in one frame: the frame, its 2D box, mask and back-projected cloud."""

    frame: Frame
    box: np.ndarray
    """(4,) xyxy pixels."""
    mask: np.ndarray
    """(H, W) bool."""
    points: np.ndarray
    """(N, 3) float32 world points, metres (may be empty)."""


def analyse_query(perception: Perception, query: str, trace: Trace) -> QueryAnalysisAnswer | None:
    """Ask the VLM for target class, anchor classes and relation; None when it cannot say."""
    with trace.timed("query_analysis"):
        ans = ask_with_feedback(perception.vlm, QueryAnalysis(query=query))
    trace.add_usage(ans)
    trace.log(
        "query_analysis", valid=ans.valid, target_class=getattr(ans, "target_class", ""),
        anchor_classes=getattr(ans, "anchor_classes", []), relation=getattr(ans, "relation", ""),
    )
    if not ans.valid or not ans.target_class:
        return None
    return ans


def filter_detections(dets: Detections2D, frame: Frame, cfg: GrounderConfig) -> Detections2D:
    """Drop low-confidence and whole-image boxes."""
    if len(dets) == 0:
        return dets
    h, w = frame.shape
    keep = (dets.scores >= cfg.score_threshold) & (dets.area <= cfg.max_box_fraction * h * w)
    return dets.filter(keep)


def detect_class(
    perception: Perception, frame: Frame, phrase: str, cfg: GrounderConfig,
    accepted: set[str] | None = None,
) -> Detections2D:
    """Detections of ``phrase`` in ``frame`` after filtering; ``accepted`` limits labels."""
    dets = filter_detections(perception.detector.detect(frame, [phrase]), frame, cfg)
    if accepted is not None and len(dets):
        dets = dets.filter(np.array([lab in accepted for lab in dets.labels]))
    return dets


def to_full_resolution(dets: Detections2D, small: Frame, full: Frame) -> Detections2D:
    """Boxes detected on a preview (pixel u' = block ``s*u' .. s*u' + s - 1``) in ``full``'s pixels."""
    if len(dets) == 0:
        return dets
    s = full.shape[1] / small.shape[1]
    xyxy = dets.xyxy.astype(np.float64) * s
    xyxy[:, 2:] += s - 1
    h, w = full.shape
    xyxy = np.clip(xyxy, 0, [w - 1, h - 1, w - 1, h - 1])
    return Detections2D(xyxy, dets.scores, dets.labels)


def detect_views(
    perception: Perception, frames: list[Frame], phrases: list[str], cfg: GrounderConfig, trace: Trace,
    *, previews: bool = False,
) -> list[Detections2D]:
    """Per frame, the filtered detections of any of ``phrases`` (one detector pass per frame),
    each labelled with the phrase it names, in the frame's pixels.

    With ``previews`` the detector looks at quarter-resolution previews (``cgb.env.preview``:
    enough to tell which frames show a class and roughly where) and the boxes are
    mapped back. Labels equal to a phrase count; other words the detector used count
    when the category judge says they name that phrase's class (and are relabelled to it).
    """
    per_frame = []
    for f in frames:
        look = preview(f) if previews else f
        d = filter_detections(perception.detector.detect(look, phrases), look, cfg)
        per_frame.append(to_full_resolution(d, look, f) if look is not f else d)
    labels = sorted({lab for d in per_frame for lab in d.labels})
    rename = {lab: lab for lab in labels if lab in phrases}
    others = [lab for lab in labels if lab not in phrases]
    for p in phrases if others else []:  # only ask when the detector used other words
        ans = perception.vlm.ask(CategoryJudge(target_class=p, candidates=others))
        trace.add_usage(ans)
        if ans.valid:
            rename.update({lab: p for lab in set(ans.matching) & set(others) if lab not in rename})
    out = []
    for d in per_frame:
        keep = np.array([lab in rename for lab in d.labels], bool)
        kept = d.filter(keep) if len(d) else d
        out.append(Detections2D(kept.xyxy, kept.scores, [rename[lab] for lab in kept.labels]) if len(kept) else kept)
    return out


def preselect_views(
    perception: Perception, frames: list[Frame], phrase: str | list[str], cfg: GrounderConfig, trace: Trace,
    module: str = "preselection",
) -> list[int]:
    """Indices of frames in which the detector finds any of ``phrase`` (``detect_views``)."""
    phrases = [phrase] if isinstance(phrase, str) else list(phrase)
    with trace.timed(module):
        # Which frames show the class, not where: quarter-resolution previews keep that answer.
        per_frame = detect_views(perception, frames, phrases, cfg, trace, previews=True)
        keep = [i for i, d in enumerate(per_frame) if len(d)]
    trace.log(module, phrase=", ".join(phrases), kept=[frame_key(frames[i]) for i in keep], total=len(frames))
    return keep


def image_ids(frames: list[Frame]) -> list[int]:
    """Ids to draw on frames for the VLM: their own ``frame_id`` when unique and set, else positions."""
    ids = [f.frame_id for f in frames]
    if len(set(ids)) == len(ids) and min(ids, default=0) >= 0:
        return ids
    return list(range(len(frames)))


def subsample(indices: list[int], limit: int) -> list[int]:
    """At most ``limit`` indices, evenly spread, order kept."""
    if len(indices) <= limit:
        return list(indices)
    pick = np.linspace(0, len(indices) - 1, limit).round().astype(int)
    return [indices[i] for i in pick]


def select_image(
    perception: Perception, query: str, analysis: QueryAnalysisAnswer, frames: list[Frame],
    cfg: GrounderConfig, trace: Trace,
) -> tuple[int | None, str]:
    """VLM-Grounder's target-image selection: (index into ``frames`` or None, the model's description)."""
    if not frames:
        return None, ""
    ids = image_ids(frames)
    q = ImageSelection(
        images=frames, image_ids=ids, query=query, target_class=analysis.target_class,
        anchor_classes=list(analysis.anchor_classes),
    )
    with trace.timed("image_selection"):
        ans = ask_with_feedback(perception.vlm, q, cfg.max_tries)
    trace.add_usage(ans)
    chosen = ans.image_id if ans.valid else None
    index = ids.index(chosen) if chosen is not None and chosen in ids else None
    trace.log(
        "image_selection", valid=ans.valid, image_id=chosen, n_candidates=len(ids),
        frame=None if index is None else frame_key(frames[index]),
    )
    return index, getattr(ans, "description", "") or ""


def choose_box(
    perception: Perception, query: str, target_class: str, frame: Frame, cfg: GrounderConfig,
    trace: Trace, module: str = "box_choice", *, anchor_class: str = "", description: str = "",
    detections: Detections2D | None = None,
) -> np.ndarray | None:
    """Detect the target class in ``frame`` (or take ``detections`` made already) and let the
    VLM pick the box (skip with one box)."""
    with trace.timed(module):
        dets = detections if detections is not None else detect_class(perception, frame, target_class, cfg)
        if len(dets) == 0:
            trace.log(module, n_boxes=0, frame=frame_key(frame), box=None)
            return None
        index: int | None = 0
        if len(dets) > 1:
            ans = ask_with_feedback(
                perception.vlm,
                BoxChoice(
                    query=query, target_class=target_class, image=frame, detections=dets,
                    anchor_class=anchor_class, description=description,
                ),
                cfg.max_tries,
            )
            trace.add_usage(ans)
            index = ans.box_index if ans.valid else None
            if index is None or not 0 <= index < len(dets):
                trace.log(module, n_boxes=len(dets), frame=frame_key(frame), box=None,
                          boxes=dets.xyxy.round(1).tolist())
                return None
    box = dets.xyxy[index]
    trace.log(
        module, n_boxes=len(dets), frame=frame_key(frame), box=[float(v) for v in box],
        boxes=dets.xyxy.round(1).tolist(),
    )
    return box


def segment_target(perception: Perception, frame: Frame, box: np.ndarray) -> TargetView:
    """SAM with the box and its centre as a positive point -> refined mask -> world points."""
    centre = np.array([(box[0] + box[2]) / 2, (box[1] + box[3]) / 2], dtype=np.float32)
    raw = perception.segmenter.segment(frame, box, centre)
    mask = proj.refine_mask(raw, erode_px=proj.erode_px_for(frame))
    if not mask.any():  # erosion ate a thin object: keep the raw mask
        mask = raw.astype(bool)
    points = proj.mask_to_points(frame, mask)
    return TargetView(frame, np.asarray(box, np.float32), mask, points)


def best_mask_for_cloud(
    perception: Perception, frame: Frame, target_class: str, ref_points: np.ndarray, cfg: GrounderConfig
) -> TargetView | None:
    """The detection in ``frame`` whose mask covers most of the visible reference cloud
    (``projection.match_mask``: occlusion-aware, boxes that miss the cloud are not segmented)."""
    got = proj.match_mask(
        frame, ref_points, perception.detector, perception.segmenter, target_class,
        min_score=cfg.score_threshold, max_box_share=cfg.max_box_fraction,
    )
    if got is None:
        return None
    raw = got[0]
    mask = proj.refine_mask(raw, erode_px=proj.erode_px_for(frame))
    if not mask.any():
        mask = raw
    rows, cols = np.nonzero(mask.any(axis=1))[0], np.nonzero(mask.any(axis=0))[0]
    box = np.array([cols[0], rows[0], cols[-1], rows[-1]], np.float32)
    return TargetView(frame, box, mask, proj.mask_to_points(frame, mask))


def ground_in_frames(
    perception: Perception, query: str, frames: list[Frame], trace: Trace,
    cfg: GrounderConfig | None = None, analysis: QueryAnalysisAnswer | None = None,
) -> Box3D | None:
    """The whole VLM-Grounder pipeline over ``frames``; returns the fused box or None."""
    cfg = cfg or GrounderConfig()
    if analysis is None:
        analysis = analyse_query(perception, query, trace)
        if analysis is None:
            return None
    idx = list(range(len(frames)))
    if cfg.preselect:
        idx = preselect_views(perception, frames, analysis.target_class, cfg, trace)
        if not idx:
            return None
    idx = subsample(idx, cfg.max_views)
    candidates = [frames[i] for i in idx]
    chosen, description = select_image(perception, query, analysis, candidates, cfg, trace)
    if chosen is None:
        return None
    target_frame = candidates[chosen]
    anchor = analysis.anchor_classes[0] if analysis.anchor_classes else ""
    box2d = choose_box(
        perception, query, analysis.target_class, target_frame, cfg, trace,
        anchor_class=anchor, description=description,
    )
    if box2d is None:
        return None
    with trace.timed("projection"):
        ref = segment_target(perception, target_frame, box2d)
        if len(ref.points) == 0:
            trace.log("projection", points=0, box=None)
            return None
        others = [f for f in candidates if f is not target_frame]
        picked = proj.select_ensemble_frames(ref.points, others, max_frames=cfg.ensemble - 1)
        clouds = [ref.points]
        for j in picked:
            view = best_mask_for_cloud(perception, others[j], analysis.target_class, ref.points, cfg)
            if view is not None and len(view.points):
                clouds.append(view.points)
        fused = proj.clean_cloud(np.concatenate(clouds), seed=cfg.seed)
        box = proj.box_of(fused if len(fused) else ref.points)
    trace.log(
        "projection", frame=frame_key(target_frame), ensemble=[frame_key(others[j]) for j in picked],
        points=int(len(fused)), box=None if box is None else box.to_list(),
    )
    return box
