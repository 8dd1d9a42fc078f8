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
4. Changed: MCG's search - SRAS from the anchor if it stayed, else OSS for the
   anchor at the room centre then SRAS (MCG does this for verifiable queries
   only and searches unverifiable ones for the target directly), OSS for the
   target if no anchor is found - with an early stop and a short route
   (``cag.search``); MCG's fallback.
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
from cgb.methods.cag.verify import Verdict, Verifier
from cgb.methods.grounder import analyse_query, split_grounder_options
from cgb.methods.mcg.context import Episode, MCGConfig
from cgb.methods.mcg.retrieval import fallback, oss_search
from cgb.methods.mcg.space import FreeSpace
from cgb.perception.base import Perception

if TYPE_CHECKING:
    from cgb.env.environment import GroundingEnv


class ChangeAwareGrounder:
    """CAG (Method protocol). Options are ``CAGConfig`` fields (``--method-option``)."""

    name = "cag"

    def __init__(self, perception: Perception, **options: Any) -> None:
        rest, grounder = split_grounder_options(options)
        self.cfg = CAGConfig(**rest, grounder=grounder)
        self.perception = perception
        self.name = "cag" + "".join(f"[{t}]" for t in self.cfg.ablation_tags())

    def _search(self, ep: Episode, mem: MemoryView, scanner: Scanner, anchor_states: list[str]) -> Frame | None:
        """MCG's search with early stop: SRAS from a staying anchor; else find the anchor first
        (OSS at the room centre, stopping once seen) and SRAS from there; without one, OSS for the target."""
        if mem.anchors and anchor_states and anchor_states[0] != CHANGED:
            ep.trace.log("retrieval_outcome", outcome="anchor_stayed")
            return scanner.sras(mem.anchors[0].frame.pose)
        if ep.anchor_class:
            ep.trace.log("retrieval_outcome", outcome="anchor_moved")
            found = oss_search(ep, ep.centre_pose(), "anchor")
            if found is not None:
                return scanner.sras(found.pose)
        ep.trace.log("retrieval_outcome", outcome="target_search")
        return scanner.oss_target(ep.centre_pose())

    # -- the episode ---------------------------------------------------------------
    def run(self, env: GroundingEnv) -> Prediction:
        trace = Trace()
        analysis = analyse_query(self.perception, env.query, trace)
        if analysis is None:
            return Prediction(None, trace)
        memory = [env.memory[i] for i in range(len(env.memory))]
        try:
            space = FreeSpace.from_frames(memory)
        except ValueError:
            space = None
        cfg = self.cfg
        ep = Episode(
            env=env, perception=self.perception, trace=trace, memory=memory, space=space, query=env.query,
            cfg=MCGConfig(grounder=cfg.grounder, oss_early_stop_every=cfg.scan_batch),
            target_class=analysis.target_class, anchor_class=(analysis.anchor_classes or [""])[0],
            anchor_classes=list(analysis.anchor_classes),
        )
        ep.classify()
        mem = recall(ep, analysis, check=cfg.relation_check, retries=cfg.relation_retries)
        scanner = Scanner(ep, cfg, verifiable=ep.verifiable, remembered_instances=mem.target_instances)
        verifier = Verifier(ep, cfg, mem)
        # 'off': nothing is verified; the anchor is assumed where memory saw it (MCG's SRAS path).
        v = verifier.verify() if cfg.change_check != "off" else Verdict(anchors=[OCCLUDED] * len(mem.anchors))
        frame, description, path = None, "", "search"
        if v.trusted and mem.plausible and v.now is not None and mem.target is not None:
            arrival = verifier.arrival(v) if cfg.joint_check else None
            if arrival is None:
                frame, description, path = v.now, mem.target.description, "memory"
            else:
                (frame, description), path = arrival, "arrival"
        if frame is None:
            frame = self._search(ep, mem, scanner, v.anchors)
            description = scanner.description
        if frame is None and cfg.use_fallback:
            path = "fallback"
            frame = fallback(ep, None if mem.clearest is None else mem.clearest.frame_id)
            description = ""
        trace.log("target_image", found=frame is not None, path=path, fallback=path == "fallback",
                  frame=None if frame is None else frame_key(frame))
        if frame is None:
            return Prediction(None, trace)
        if path == "memory" and cfg.memory_fusion:
            return Prediction(boxes.from_memory(ep, cfg, mem.target, frame), trace)  # type: ignore[arg-type]
        return Prediction(boxes.from_today(ep, cfg, frame, description), trace)

