"""The target's 3D box: from remembered views when it stood still, else from today's views.

* Verified unchanged (``from_memory``): the remembered cloud (fused over every
  memory frame that sees the target) plus today's mask in the revisit view
  (found by projecting the remembered cloud: ``projection.match_mask``, no VLM).
* Otherwise (``locate`` + ``from_today``): the VLM's box choice in today's
  target image (given the chooser's description), the segmenter, and every
  view already taken today that sees the same object
  (``projection.fuse_ensemble``: paid for already, so free now).

Then, in both cases, extra views only for what is still unseen: with
``views='coverage'`` the few poses that add most coverage of the box's unseen
faces per second of motion (``coverage.select_views``), visited in an order of
least motion; ``'ring'`` takes MCG's ring instead; ``'none'`` nothing. Each
extra view contributes the mask that covers the cloud best (``match_mask``).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from cgb.frame import Frame
from cgb.geometry import Box3D
from cgb.methods import projection as proj
from cgb.methods.base import frame_key
from cgb.methods.cag import coverage as cov
from cgb.methods.cag.change import DEFAULT, compare_depth
from cgb.methods.cag.config import CAGConfig
from cgb.methods.cag.memory import Remembered
from cgb.methods.cag.tolerance import Tolerance
from cgb.methods.context import EpisodeContext
from cgb.methods.grounder import TargetView, choose_box, detect_class, segment_target
from cgb.methods.policies import ring_poses


def _here(ep: EpisodeContext):
    obs = ep.env.observations
    return obs[-1].pose if obs else ep.env.start_pose


def _mask_cloud(ep: EpisodeContext, frame: Frame, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """The cloud, xyxy box and mask of the detection in ``frame`` whose mask covers ``ref`` best."""
    g = ep.grounder
    got = proj.match_mask(frame, ref, ep.perception.detector, ep.perception.segmenter, ep.target_class,
                          min_score=g.score_threshold, max_box_share=g.max_box_fraction)
    if got is None:
        return np.zeros((0, 3), np.float32), None, None
    mask = proj.refine_mask(got[0], erode_px=proj.erode_px_for(frame))
    if not mask.any():
        mask = got[0]
    rows, cols = np.nonzero(mask.any(axis=1))[0], np.nonzero(mask.any(axis=0))[0]
    box = np.array([cols[0], rows[0], cols[-1], rows[-1]], np.float32)
    return proj.mask_to_points(frame, mask), box, mask


def extend_to_contact(box: Box3D, frame: Frame, mask: np.ndarray, *, thin: float = 0.03, reach: float = 0.1,
                      ring_px: int | None = None, min_points: int = 10) -> Box3D:
    """Grow a box that is thinner than ``thin`` m along an axis to the surface it rests against.

    Depth sees an object's faces turned to the camera: a picture on a wall or a
    keyboard on a desk comes out as a sheet. The surface behind it shows in a
    ring of pixels around its ``mask`` in ``frame``: the ring's points that lie
    within the box's span on the other two axes and up to ``reach`` m beyond its
    far side (away from the camera) along the thin axis mark where the object
    ends; the box is extended to their median.
    """
    ring_px = ring_px or max(2, proj.erode_px_for(frame) // 2)
    grown = ndimage.binary_dilation(mask, iterations=ring_px) & ~ndimage.binary_dilation(mask, iterations=1)
    pts = frame.intrinsics.backproject(frame.depth, frame.pose, grown).astype(np.float64)
    inside = frame.depth[mask & (frame.depth > 0)]
    if len(inside) == 0 or len(pts) == 0:
        return box
    # The ring lies up to ring_px + 1 pixels outside the mask: that far, in metres, at the object's depth.
    tol = (ring_px + 1) * float(np.median(inside)) / min(frame.intrinsics.fx, frame.intrinsics.fy) + 0.01
    lo, hi = box.min.copy(), box.max.copy()
    for axis in np.nonzero(box.size < thin)[0]:
        others = [a for a in range(3) if a != axis]
        span = np.all((pts[:, others] >= lo[others] - tol) & (pts[:, others] <= hi[others] + tol), axis=1)
        sign = 1.0 if frame.pose.forward[axis] >= 0 else -1.0  # the far side, seen from the camera
        face = hi[axis] if sign > 0 else lo[axis]
        beyond = (pts[:, axis] - face) * sign
        sel = span & (beyond > 0.002) & (beyond <= reach)
        if int(sel.sum()) >= min_points:
            end = face + sign * float(np.median(beyond[sel]))
            lo[axis], hi[axis] = min(lo[axis], end), max(hi[axis], end)
    return Box3D.from_min_max(lo, hi)


def _extra_views(ep: EpisodeContext, cfg: CAGConfig, cloud: np.ndarray, seen_frames: list[Frame]) -> list[np.ndarray]:
    """Observe the extra views ``cfg.views`` asks for; the target's cloud in each."""
    box = proj.box_of(cloud)
    if box is None or cfg.views == "none":
        return []
    obs = ep.env.observations  # candidate views are taken with the observation camera
    intr = obs[-1].intrinsics if obs else (seen_frames or ep.memory)[0].intrinsics
    if cfg.views == "ring":
        poses = ring_poses(box.center, float(np.linalg.norm(box.size)), ep.space)
        coverage = None
    else:
        surface = cov.box_surface(box)
        seen = cov.coverage_of(surface, seen_frames)
        before = float(surface.weights[seen].sum())
        cands = cov.ring_candidates(box, ep.space)
        poses, coverage = cov.select_views(
            surface, seen, cands, intr, _here(ep), max_views=cfg.max_views, target=cfg.coverage_target,
        )
        ep.trace.log("coverage", before=round(before, 3), after=round(coverage, 3), candidates=len(cands),
                     chosen=len(poses))
    if cfg.route:
        poses = cov.order_poses(_here(ep), poses)
    if not poses:
        return []
    frames = ep.look(poses, "extra_views")
    clouds = []
    with ep.trace.timed("projection"):
        for f in frames:
            pts, _, _ = _mask_cloud(ep, f, cloud)
            if len(pts):
                clouds.append(proj.clean_cloud(pts, seed=ep.grounder.seed))
    return clouds


def _finish(ep: EpisodeContext, clouds: list[np.ndarray], stage: str, contact: tuple[Frame, np.ndarray] | None,
            **log) -> Box3D | None:
    """Box of the union of the (each already cleaned) clouds, grown to a contact surface when thin."""
    clouds = [c for c in clouds if len(c)]
    if not clouds:
        ep.trace.log("projection", stage=stage, box=None, **log)
        return None
    fused = np.concatenate(clouds)
    box = proj.box_of(fused)
    if box is not None and contact is not None:
        box = extend_to_contact(box, *contact)
    ep.trace.log("projection", stage=stage, clouds=len(clouds), points=int(len(fused)),
                 box=None if box is None else box.to_list(), **log)
    return box


def seen_today(ep: EpisodeContext, target: Remembered, now: Frame, tol: Tolerance = DEFAULT,
               ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """The remembered target in today's revisit view: (cloud, xyxy box, mask) of the target-class
    detection that covers the remembered cloud (no VLM question), or an empty cloud and Nones.
    ``tol.to_today`` brings the remembered cloud to where today's frames have it."""
    with ep.trace.timed("projection"):
        today, box2d, mask = _mask_cloud(ep, now, tol.today(target.points))
        dets = detect_class(ep.perception, now, ep.target_class, ep.grounder)
    ep.trace.log("box_choice", n_boxes=len(dets), frame=frame_key(now),
                 box=None if box2d is None else [float(v) for v in box2d], boxes=dets.xyxy.round(1).tolist(),
                 how="remembered cloud")
    return today, box2d, mask


def from_memory(ep: EpisodeContext, cfg: CAGConfig, target: Remembered, now: Frame,
                today: tuple[np.ndarray, np.ndarray | None, np.ndarray | None],
                tol: Tolerance = DEFAULT) -> Box3D | None:
    """Box of a target verified unchanged: remembered views (aligned to today by ``tol.to_today``)
    + today's revisit (``seen_today``) + extra views."""
    today_pts, _, mask = today
    clouds = [tol.today(target.points), proj.clean_cloud(today_pts, seed=ep.grounder.seed)]
    cloud = np.concatenate([c for c in clouds if len(c)])
    clouds += _extra_views(ep, cfg, cloud, [*target.views, now])
    contact = None if mask is None else (now, mask)
    return _finish(ep, clouds, "memory", contact, memory_views=[frame_key(f) for f in target.views])


def stood_there(points: np.ndarray, now: Frame, memory: list[Frame], tol: Tolerance = DEFAULT, *,
                min_seen: float = 0.3, min_agree: float = 0.8) -> list[Frame]:
    """The memory frames that saw today's object (``points``, seen in ``now``) at the same place.

    ``change.compare_depth`` from today's view to each memory frame: of the
    object's points the memory frame does not see hidden behind something, at
    least ``min_agree`` must agree in depth and colour, and they must be at
    least ``min_seen`` of all its points inside that frame.
    """
    out = []
    for m in memory:
        c = compare_depth(points, now, m, tol, before_is_memory=False, max_points=1500)
        if c.points and c.agree >= min_seen and c.agree >= min_agree * (c.agree + c.farther):
            out.append(m)
    return out


def locate(ep: EpisodeContext, frame: Frame, description: str) -> TargetView | None:
    """The target in today's ``frame``: the VLM's box choice (given ``description``) and its mask and cloud."""
    box2d = choose_box(ep.perception, ep.query, ep.target_class, frame, ep.grounder, ep.trace,
                       anchor_class=ep.anchor_class, description=description)
    if box2d is None:
        return None
    with ep.trace.timed("projection"):
        view = segment_target(ep.perception, frame, box2d)
    return view if len(view.points) else None


def from_today(ep: EpisodeContext, cfg: CAGConfig, view: TargetView, tol: Tolerance = DEFAULT) -> Box3D | None:
    """Box of a target located in today's ``view``: its cloud, the views that see it (+ extra views).

    ``tol``: the change checks' tolerances (as the episode measured them).

    The views are today's observations and, with ``memory_fusion``, the memory
    frames that show the object where it stands today (``stood_there``: found
    by a search, yet unchanged), which cost nothing.
    """
    g, frame = ep.grounder, view.frame
    with ep.trace.timed("projection"):
        others = [f for f in ep.env.observations if f is not frame]
        if cfg.memory_fusion:
            others += stood_there(view.points, frame, ep.memory, tol)
        ens = proj.fuse_ensemble(view.points, others, ep.perception.detector, ep.perception.segmenter,
                                 ep.target_class, max_frames=2 * (g.ensemble - 1), min_score=g.score_threshold,
                                 max_box_share=g.max_box_fraction, seed=g.seed)
    used = [others[i] for i in ens.used]
    cloud = ens.points if len(ens.points) else proj.clean_cloud(view.points, seed=g.seed)
    clouds = [cloud, *_extra_views(ep, cfg, cloud, [frame, *used])]
    return _finish(ep, clouds, "today", (frame, view.mask), frame=frame_key(frame),
                   ensemble=[frame_key(f) for f in used])
