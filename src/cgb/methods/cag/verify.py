"""Verify memory's answer today with as few views as possible.

1. Revisit the verification view (``memory.verification_frame``) and judge the
   target and each anchor there (``change.compare_depth``, or MCG's VLM Compare,
   or both); anchors that view does not show are judged from their own memory
   views, visited in an order of least motion.
2. Unchanged target and anchors settle a support / vertical query: the relation
   memory resolved holds today. A proximity or between query can still have
   changed through a *third* object: a target-class object that moved in or was
   added near the anchor. So the scope of the relation (the disc around the
   anchor out to the remembered target, plus a margin; for between, the band
   between the anchors) is sampled at the remembered target's height, and the
   memory poses that see most of it unoccluded (by memory's depth) per second of
   motion are revisited, at most ``scope_views`` beyond the verification view.
3. In each of these views, every target-class detection whose surface memory
   did not have there (``change.new_surface_share``) is an arrival. Only if some
   object arrived is the VLM asked which object the query means; its choice
   replaces memory's answer only when it is one of the arrivals.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cgb.frame import Frame
from cgb.methods.base import Trace, frame_key
from cgb.methods.cag.change import CHANGED, UNCHANGED, UNSEEN, compare_depth, new_surface_share
from cgb.methods.cag.config import CAGConfig
from cgb.methods.cag.coverage import motion_seconds, order_poses
from cgb.methods.cag.memory import MemoryView, Remembered, verification_frame
from cgb.methods.cag.tolerance import Tolerance, calibrate
from cgb.methods.context import EpisodeContext, frame_by_id, ids_of
from cgb.methods.grounder import choose_box, detect_class, segment_target
from cgb.perception.detections import box_iou_2d
from cgb.perception.questions import Compare, SRASTargetChoice


@dataclass
class Verdict:
    """What the revisits found."""

    trusted: bool = False
    """Target and anchors unchanged: memory's answer holds."""
    now: Frame | None = None
    """Today's verification view."""
    before: Frame | None = None
    """Its memory frame."""
    target: str | None = None
    """The target's state ('unchanged', 'changed', 'occluded', 'unseen'), None if not checked."""
    anchors: list[str] = field(default_factory=list)
    """Each anchor's state."""


def _here(ep: EpisodeContext):
    obs = ep.env.observations
    return obs[-1].pose if obs else ep.env.start_pose


class Verifier:
    """Revisits, change checks and the arrival check for one episode."""

    def __init__(self, ep: EpisodeContext, cfg: CAGConfig, mem: MemoryView) -> None:
        self.ep, self.cfg, self.mem = ep, cfg, mem
        self.tol = Tolerance(depth_abs=cfg.depth_tol, colour=cfg.colour_tol)
        """The change checks' tolerances: the configured ones until a revisit measures them."""
        self._measured = cfg.tolerance == "fixed"

    def measure(self, before: Frame, now: Frame) -> None:
        """Tolerances from the first revisit (memory frame and today's view at one pose), once."""
        if self._measured:
            return
        tol = calibrate(before, now, self.tol)
        self._measured = tol.source != "fixed"
        self.tol = tol
        self.ep.trace.log("tolerance", memory=frame_key(before), now=frame_key(now), **tol.to_dict())

    def state(self, obj: Remembered, before: Frame, now: Frame, name: str) -> str:
        """'unchanged', 'changed', 'occluded' or 'unseen' for ``obj`` revisited at ``before``'s pose."""
        ep, mode = self.ep, self.cfg.change_check
        self.measure(before, now)
        verdict = None
        if mode in ("depth", "both"):
            check = compare_depth(obj.points, before, now, self.tol, min_agree=self.cfg.agree_share)
            verdict = check.verdict
            ep.trace.log("change", object_class=name, how="depth", memory=frame_key(before), now=frame_key(now),
                         **check.to_dict())
        if mode in ("compare", "both") and verdict in (None, UNCHANGED):
            ans = ep.ask(Compare(object_class=name, before=before, after=now), "compare")
            same = bool(ans.valid and ans.same_position)
            ep.trace.log("compare", object_class=name, memory=frame_key(before), now=frame_key(now), same=same)
            verdict = UNCHANGED if same else CHANGED
        return verdict or CHANGED

    def _anchor_name(self, i: int) -> str:
        names = self.ep.anchor_classes
        return names[i] if i < len(names) else self.ep.anchor_class

    def verify(self) -> Verdict:
        ep, mem = self.ep, self.mem
        v = Verdict()
        states: list[str | None] = [None] * len(mem.anchors)
        if mem.target is not None:
            v.before = verification_frame(ep, mem, _here(ep))
            if v.before is not None:
                v.now = ep.look([v.before.pose], "verify")[0]
                v.target = self.state(mem.target, v.before, v.now, ep.target_class)
                for i, a in enumerate(mem.anchors):
                    s = self.state(a, v.before, v.now, self._anchor_name(i))
                    states[i] = None if s == UNSEEN else s
        missing = [i for i, s in enumerate(states) if s is None]
        if missing:  # anchors the verification view does not show: their own memory views
            frames: dict[int, Frame] = {}
            for i in missing:
                frames.setdefault(id(mem.anchors[i].frame.pose), mem.anchors[i].frame)
            poses = [f.pose for f in frames.values()]
            for pose in order_poses(_here(ep), poses) if self.cfg.route else poses:
                before = frames[id(pose)]
                seen = ep.look([pose], "revisit_anchor")[0]
                for i in missing:
                    if mem.anchors[i].frame is before:
                        states[i] = self.state(mem.anchors[i], before, seen, self._anchor_name(i))
        v.anchors = [s or CHANGED for s in states]
        need = min(2 if ep.direction == "between" else 1, len(ep.anchor_classes))
        v.trusted = (v.target == UNCHANGED and len(mem.anchors) >= need and all(s == UNCHANGED for s in v.anchors))
        ep.trace.log("verify", target=v.target, anchors=v.anchors, trusted=v.trusted,
                     frame=None if v.now is None else frame_key(v.now))
        return v

    # -- the relation's scope and arrivals ----------------------------------------------
    def scope_points(self) -> np.ndarray:
        """(K, 3) points where a newcomer would change a proximity / between answer."""
        ep, mem = self.ep, self.mem
        if mem.target is None or not mem.anchors:
            return np.zeros((0, 3))
        t = mem.target.centroid
        step = 0.3
        if ep.direction == "between" and len(mem.anchors) >= 2:
            a, b = mem.anchors[0].centroid[:2], mem.anchors[1].centroid[:2]
            lo, hi = np.minimum(a, b) - 0.6, np.maximum(a, b) + 0.6
        else:
            a = mem.anchors[0].centroid[:2]
            r = float(np.linalg.norm(t[:2] - a)) + 0.5
            lo, hi = a - r, a + r
        xs, ys = np.arange(lo[0], hi[0] + 1e-9, step), np.arange(lo[1], hi[1] + 1e-9, step)
        grid = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)
        if ep.direction == "between" and len(mem.anchors) >= 2:
            d = b - a
            s = np.clip(((grid - a) @ d) / max(float(d @ d), 1e-9), 0, 1)
            keep = np.linalg.norm(grid - (a + s[:, None] * d), axis=1) <= 0.6
        else:
            keep = np.linalg.norm(grid - a, axis=1) <= r
        if ep.space is not None:
            keep &= np.all((grid >= ep.space.lo - 0.3) & (grid <= ep.space.hi + 0.3), axis=1)
        grid = grid[keep]
        return np.c_[grid, np.full(len(grid), t[2])]

    @staticmethod
    def _sees(points: np.ndarray, frame: Frame, tol: float = 0.1) -> np.ndarray:
        """(K,) bool: points inside ``frame`` (5% border), 0.3-5 m ahead and not behind its depth."""
        k = frame.intrinsics
        uv, z = k.project(points, frame.pose)
        bu, bv = 0.05 * k.width, 0.05 * k.height
        ok = (z > 0.3) & (z < 5.0) & (uv[:, 0] >= bu) & (uv[:, 0] <= k.width - 1 - bu)
        ok &= (uv[:, 1] >= bv) & (uv[:, 1] <= k.height - 1 - bv)
        if ok.any():
            px = np.rint(uv[ok]).astype(np.int64)
            d = frame.depth[px[:, 1], px[:, 0]]
            ok[np.nonzero(ok)[0]] = (d <= 0) | (d >= z[ok] - tol)
        return ok

    def scope_views(self, v: Verdict) -> list[tuple[Frame, Frame]]:
        """(today, memory) pairs of the views that cover the relation's scope (the verification view first)."""
        assert v.now is not None and v.before is not None
        pairs = [(v.now, v.before)]
        pts = self.scope_points()
        if len(pts) == 0 or self.cfg.scope_views <= 0:
            return pairs
        seen = self._sees(pts, v.before)
        chosen: list[Frame] = []
        here = v.now.pose
        cover = [(f, self._sees(pts, f)) for f in self.ep.memory if f is not v.before]
        while len(chosen) < self.cfg.scope_views and seen.mean() < 0.8:
            best, score = None, -np.inf
            for f, c in cover:
                gain = float((c & ~seen).mean())
                s = gain - motion_seconds(here, f.pose) / 40.0
                if gain >= 0.1 and s > score:
                    best, score = (f, c), s
            if best is None:
                break
            chosen.append(best[0])
            seen |= best[1]
            here = best[0].pose
        self.ep.trace.log("scope", points=len(pts), covered=round(float(seen.mean()), 3), views=len(chosen))
        if chosen:
            order = order_poses(v.now.pose, [f.pose for f in chosen]) if self.cfg.route else [f.pose for f in chosen]
            mem_of = {id(f.pose): f for f in chosen}
            frames = self.ep.look(order, "scope")
            pairs += [(now, mem_of[id(p)]) for now, p in zip(frames, order, strict=True)]
        return pairs

    def arrival(self, v: Verdict) -> tuple[Frame, str] | None:
        """A target-class newcomer the VLM picks for the query, as (today's frame, description), or None."""
        ep, g = self.ep, self.ep.grounder
        pairs = self.scope_views(v) if ep.verifiable is False else [(v.now, v.before)]
        arrived: dict[int, list[np.ndarray]] = {}
        for k, (now, before) in enumerate(pairs):
            for b in detect_class(ep.perception, now, ep.target_class, g).xyxy:
                pts = segment_target(ep.perception, now, b).points
                if len(pts) and new_surface_share(pts, now, before, self.tol) >= 0.5:
                    arrived.setdefault(k, []).append(b)
        ep.trace.log("joint_check", views=len(pairs), arrived=sum(len(b) for b in arrived.values()))
        if not arrived:
            return None
        frames = [now for now, _ in pairs]
        q = SRASTargetChoice(images=frames, image_ids=ids_of(frames), query=ep.query,
                             target_class=ep.target_class, anchor_class=ep.anchor_class)
        ans = ep.ask(q, "joint_check_choice")
        chosen = frame_by_id(q, ans.image_id if ans.valid else None)
        if chosen is None or not ans.found:
            return None
        k = next(i for i, f in enumerate(frames) if f is chosen)
        description = getattr(ans, "description", "") or ""
        box = choose_box(ep.perception, ep.query, ep.target_class, chosen, g, Trace(), anchor_class=ep.anchor_class,
                         description=description)
        newcomer = box is not None and k in arrived and float(box_iou_2d(np.asarray(arrived[k]), box[None]).max()) >= 0.5
        ep.trace.log("joint_check_choice", frame=frame_key(chosen), newcomer=newcomer)
        return (chosen, description) if newcomer else None
