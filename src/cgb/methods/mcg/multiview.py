"""Multi-view projection (paper appendix "Multi-view Projection").

1. Reference cloud: detector boxes on the target image (whole-image boxes
   dropped), the VLM picks one on the numbered image, SAM with the box and its
   centre, denoised back-projection.
2. Surround scan: 16 views on a 30-deg ring around the reference centre c
   (radius max(l/2, 1.5 m)); the VLM keeps up to 4 that show the target best.
   In each, every detection is segmented and back-projected and the cloud whose
   centroid is nearest c is kept - if within 0.25 m of c, unless the VLM says
   the object is large or cut by the image border.
3. Filtering: each cloud downsampled to 10% and cleaned (statistical outliers,
   k = 5, std 1.0); clouds sorted by box volume, leading ones >= 2.2x the next
   dropped; the rest fused with the reference cloud; axis-aligned box.

The box choice gets the description the image-choosing step gave of the target
(its place in the image), as the paper's box-choice question does. ``ring``
selects the ring: 'free-space' (default) moves or drops poses outside the
remembered free space, 'paper' keeps all 16.

``mode`` selects the ablation rows: 'single' stops after step 1, 'ring' fuses
every ring view's nearest cloud without the VLM view choice, gate or volume
filter, 'ring+filter' is the full module.
"""

from __future__ import annotations

import numpy as np

from cgb.frame import Frame
from cgb.geometry import Box3D
from cgb.methods import projection as proj
from cgb.methods.base import frame_key
from cgb.methods.context import EpisodeContext, frame_by_id, ids_of
from cgb.methods.grounder import choose_box, detect_class, segment_target
from cgb.methods.mcg.config import MCGConfig
from cgb.methods.policies import ring_poses
from cgb.perception.questions import GoodViews, SizeLimit


def nearest_cloud(ep: EpisodeContext, frame: Frame, centre: np.ndarray) -> tuple[np.ndarray, float] | None:
    """Among the target-class detections in ``frame``, the cloud whose centroid is nearest ``centre``."""
    dets = detect_class(ep.perception, frame, ep.target_class, ep.grounder)
    best: tuple[np.ndarray, float] | None = None
    for box in dets.xyxy:
        pts = segment_target(ep.perception, frame, box).points
        if len(pts) == 0:
            continue
        d = float(np.linalg.norm(pts.mean(axis=0) - centre))
        if best is None or d < best[1]:
            best = (pts, d)
    return best


def project_target(ep: EpisodeContext, cfg: MCGConfig, target: Frame) -> Box3D | None:
    """Box of the target seen in ``target`` (a current-scene frame), refined by the surround scan."""
    box2d = choose_box(
        ep.perception, ep.query, ep.target_class, target, ep.grounder, ep.trace, anchor_class=ep.anchor_class,
        description=ep.description,
    )
    if box2d is None:
        return None
    with ep.trace.timed("projection"):
        ref = segment_target(ep.perception, target, box2d)
    if len(ref.points) == 0:
        ep.trace.log("projection", stage="reference", points=0, box=None)
        return None
    ref_box = proj.box_of(ref.points)
    ep.trace.log("projection", stage="reference", frame=frame_key(target), points=int(len(ref.points)),
                 box=None if ref_box is None else ref_box.to_list())
    mode = cfg.projection
    if mode == "single" or ref_box is None:
        return ref_box
    centre = ref_box.center
    diagonal = float(np.linalg.norm(ref_box.size))
    space = ep.space if cfg.ring == "free-space" else None  # 'paper': all 16 poses as given
    frames = ep.look(ring_poses(centre, diagonal, space), "ring")
    if mode == "ring+filter" and frames:
        q = GoodViews(
            images=frames, image_ids=ids_of(frames), target_class=ep.target_class, target_point=centre,
            reference=target, reference_box=box2d,
        )
        ans = ep.ask(q, "good_views")
        chosen = [frame_by_id(q, i) for i in (ans.image_ids if ans.valid else [])][:4]
        views = [f for f in chosen if f is not None]
        lim = ep.ask(SizeLimit(target_class=ep.target_class, image=target, box=box2d), "size_limit")
        unlimited = bool(lim.valid and (lim.large or lim.cut_off))
    else:
        views, unlimited = frames, True
    clouds: list[np.ndarray] = []
    with ep.trace.timed("projection"):
        for f in views:
            got = nearest_cloud(ep, f, centre)
            if got is None:
                continue
            pts, dist = got
            if mode == "ring+filter" and not unlimited and dist > cfg.gate_distance:
                continue
            clouds.append(proj.clean_cloud(pts, seed=ep.grounder.seed) if mode == "ring+filter" else pts)
        if mode == "ring+filter":
            clouds = proj.volume_filter([c for c in clouds if len(c)], ratio=cfg.volume_ratio)
        fused = np.concatenate([ref.points, *clouds]) if clouds else ref.points
        box = proj.box_of(fused)
    ep.trace.log(
        "projection", stage="fused", ring_views=len(frames), good_views=[frame_key(f) for f in views],
        kept=len(clouds), unlimited=unlimited, box=None if box is None else box.to_list(),
    )
    return box
