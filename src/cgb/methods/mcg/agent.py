"""Mem-ChangingGrounder: classify the query, retrieve from memory, explore where
needed (OSS / SRAS), fall back, then fuse multi-view evidence into a box."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from cgb.methods.base import Prediction, Trace, frame_key
from cgb.methods.baselines import wandering_route
from cgb.methods.context import open_context
from cgb.methods.grounder import split_grounder_options
from cgb.methods.mcg.config import MCGConfig
from cgb.methods.mcg.multiview import project_target
from cgb.methods.mcg.retrieval import ground_unverifiable, ground_verifiable
from cgb.methods.scans import fallback
from cgb.perception.base import Perception

if TYPE_CHECKING:
    from cgb.env.environment import GroundingEnv


def _wandering_order(env: GroundingEnv) -> list:
    """The Wandering route: start at the sequence pose nearest the start, then onwards, wrapping."""
    return wandering_route(env.start_pose, list(env.sequence_poses))


class MemChangingGrounder:
    """MCG (Method protocol). Options are ``MCGConfig`` fields (``--method-option``)."""

    name = "mcg"

    def __init__(self, perception: Perception, **options: Any) -> None:
        rest, grounder = split_grounder_options(options)
        self.cfg = MCGConfig(**rest, grounder=grounder)
        self.perception = perception
        suffix = []
        if not self.cfg.use_memory:
            suffix.append("no-memory")
        if not self.cfg.use_fallback:
            suffix.append("no-fallback")
        if self.cfg.projection != "ring+filter":
            suffix.append(f"proj-{self.cfg.projection}")
        if self.cfg.ring != "free-space":
            suffix.append(f"ring-{self.cfg.ring}")
        self.name = "mcg" + "".join(f"[{s}]" for s in suffix)

    def _wandering_memory(self, env: GroundingEnv, trace: Trace) -> list:
        """The "without memory" ablation's memory: views taken along Wandering's route (paid)."""
        route = _wandering_order(env)[:: self.cfg.no_memory_stride]
        with trace.timed("observe:no_memory"):
            frames = [env.observe(p) for p in route]
        trace.log("observe", purpose="no_memory", count=len(frames))
        return frames

    def run(self, env: GroundingEnv) -> Prediction:
        trace = Trace()
        ep = open_context(env, self.perception, self.cfg.grounder, trace, scan_batch=self.cfg.oss_early_stop_every,
                          memory=None if self.cfg.use_memory else lambda: self._wandering_memory(env, trace))
        if ep is None:
            return Prediction(None, trace)
        if not ep.anchor_class:
            target, clear_id = None, None
        elif ep.verifiable:
            target, clear_id = ground_verifiable(ep)
        else:
            target, clear_id = ground_unverifiable(ep)
        used_fallback = False
        if target is None and self.cfg.use_fallback:
            used_fallback = True
            target = fallback(ep, clear_id)
        trace.log(
            "target_image", found=target is not None, fallback=used_fallback,
            frame=None if target is None else frame_key(target),
        )
        if target is None:
            return Prediction(None, trace)
        return Prediction(project_target(ep, self.cfg, target), trace)
