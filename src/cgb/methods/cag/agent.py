"""The change-aware grounder (CAG): trust memory where the room did not change, look only where it did.

1. Query analysis, classification and relation parsing (MCG's questions).
2. Recall (free): the target and the anchors as memory shows them, with clouds
   fused over every memory frame that sees them (``cag.memory``).
3. Verify (one or two observations): revisit the memory pose that shows target
   and anchors together best per second of motion and compare today's depth with
   the remembered surface of each (``cag.change``; or MCG's VLM Compare).
   Unchanged target and anchors: the relation memory resolved still holds,
   unless a target-class object arrived in view since (moved in or added),
   which the VLM is then asked about (``joint_check``).
4. Changed: MCG's search - SRAS from the anchor if it stayed; else OSS for the
   anchor at the room centre then SRAS (verifiable queries) or OSS for the
   target (the others, or no anchor found) - with an early stop and a short
   route (``cag.search``); MCG's fallback.
5. Box (``cag.box``): an unchanged target's box comes from the remembered views
   plus today's revisit; a moved one's from today's views; extra views only
   where the coverage of the box's faces is still short.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from cgb.frame import Frame
from cgb.methods.base import Prediction, Trace, frame_key
from cgb.methods.cag import box as boxes
from cgb.methods.cag.change import CHANGED, OCCLUDED
from cgb.methods.cag.config import CAGConfig
from cgb.methods.cag.memory import MemoryView, recall
from cgb.methods.cag.search import Scanner
from cgb.methods.cag.tolerance import Tolerance
from cgb.methods.cag.verify import Verdict, Verifier
from cgb.methods.context import EpisodeContext, open_context
from cgb.methods.grounder import detect_class, segment_target, split_grounder_options
from cgb.methods.scans import fallback, oss_search
from cgb.perception.base import Perception

if TYPE_CHECKING:
    from cgb.env.environment import GroundingEnv


def anchor_cloud(ep: EpisodeContext, frame: Frame) -> list:
    """The anchor's cloud in today's ``frame`` (its largest detection, segmented), as a one-item list."""
    dets = detect_class(ep.perception, frame, ep.anchor_class, ep.grounder)
    if len(dets) == 0:
        return []
    pts = segment_target(ep.perception, frame, dets.xyxy[int(dets.area.argmax())]).points
    return [pts] if len(pts) else []


class ChangeAwareGrounder:
    """CAG (Method protocol). Options are ``CAGConfig`` fields (``--method-option``)."""

    name = "cag"

    def __init__(self, perception: Perception, **options: Any) -> None:
        rest, grounder = split_grounder_options(options)
        self.cfg = CAGConfig(**rest, grounder=grounder)
        self.perception = perception
        self.name = "cag" + "".join(f"[{t}]" for t in self.cfg.ablation_tags())

    def _search(self, ep: EpisodeContext, mem: MemoryView, scanner: Scanner, anchor_states: list[str],
                tol: Tolerance) -> Frame | None:
        """MCG's search with early stop: SRAS from a staying anchor; else, for a verifiable query, find
        the anchor (OSS at the room centre, stopping once seen) and SRAS from there; otherwise (or
        when the anchor is not found) OSS at the centre for the target. ``tol`` aligns memory to today."""
        if mem.anchors and anchor_states and anchor_states[0] != CHANGED:
            ep.trace.log("retrieval_outcome", outcome="anchor_stayed")
            # Anchors that stayed are where memory has them; the others are unknown today.
            scanner.anchors = [tol.today(a.points) for a, s in zip(mem.anchors, anchor_states, strict=True)
                               if s != CHANGED]
            return scanner.sras(mem.anchors[0].frame.pose)
        if ep.anchor_class and ep.verifiable:
            ep.trace.log("retrieval_outcome", outcome="anchor_moved")
            found = oss_search(ep, ep.centre_pose(), "anchor")
            if found is not None:
                scanner.anchors = anchor_cloud(ep, found)
                return scanner.sras(found.pose)
        ep.trace.log("retrieval_outcome", outcome="target_search")
        return scanner.oss_target(ep.centre_pose())

    # -- the episode ---------------------------------------------------------------
    def run(self, env: GroundingEnv) -> Prediction:
        trace = Trace()
        cfg = self.cfg
        ep = open_context(env, self.perception, cfg.grounder, trace, scan_batch=cfg.scan_batch)
        if ep is None:
            return Prediction(None, trace)
        analysis = ep.analysis
        mem = recall(ep, analysis, check=cfg.relation_check, retries=cfg.relation_retries, limit=cfg.memory_views)
        scanner = Scanner(ep, cfg, verifiable=ep.verifiable, remembered_instances=mem.target_instances)
        verifier = Verifier(ep, cfg, mem)
        # 'off': nothing is verified; the anchor is assumed where memory saw it (MCG's SRAS path).
        v = verifier.verify() if cfg.change_check != "off" else Verdict(anchors=[OCCLUDED] * len(mem.anchors))
        frame, description, path, today = None, "", "search", None
        if v.trusted and mem.plausible and v.now is not None and mem.target is not None:
            today = boxes.seen_today(ep, mem.target, v.now, verifier.tol)
            # Seen as the target class by memory (two views) or today: else a false box led memory astray.
            confirmed = len(mem.target.views) >= 2 or today[2] is not None
            arrival = verifier.arrival(v) if cfg.joint_check and confirmed else None
            if not confirmed:
                ep.trace.log("retrieval_outcome", outcome="unconfirmed")
            elif arrival is None:
                frame, description, path = v.now, mem.target.description, "memory"
            else:
                (frame, description), path = arrival, "arrival"
        view = None
        if frame is None:
            frame = self._search(ep, mem, scanner, v.anchors, verifier.tol)
            description, view = scanner.description, scanner.view
        if frame is None and cfg.use_fallback:
            path = "fallback"
            frame = fallback(ep, None if mem.clearest is None else mem.clearest.frame_id)
            description = ""
        trace.log("target_image", found=frame is not None, path=path, fallback=path == "fallback",
                  frame=None if frame is None else frame_key(frame))
        if frame is None:
            return Prediction(None, trace)
        if path == "memory" and cfg.memory_fusion and today is not None and mem.target is not None:
            return Prediction(boxes.from_memory(ep, cfg, mem.target, frame, today, verifier.tol), trace)
        if view is None or view.frame is not frame:
            view = boxes.locate(ep, frame, description)
        return Prediction(None if view is None else boxes.from_today(ep, cfg, view, verifier.tol), trace)

