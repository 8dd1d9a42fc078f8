"""The paper's baselines, all on the VLM-Grounder core.

* Wandering Grounding (WG): observe every pose of S_c's own scan sequence -
  starting at the sequence pose nearest the start pose (index n), then n+1, ...,
  wrapping round to n-1 (paper appendix "Cost calculation") - then VLM-Grounder
  on all those views.
* Central Rotation Grounding (CRG): one turn at the start pose, 18 views at 20
  deg steps (Table 1: C_a = 18), then VLM-Grounder. The paper does not give the
  pitch; we tilt 20 deg down like OSS so that table tops are in view.
* Memory-Only Grounding (MOG): VLM-Grounder on the memory frames alone; no
  observation, zero cost. Memory shares the standardized frame with today, so its
  box is where the target *was*: a moved target is missed, as intended.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Any

import numpy as np

from cgb.geometry import Pose, pose_from_yaw_pitch
from cgb.methods.base import Prediction, Trace
from cgb.methods.grounder import GrounderConfig, ground_in_frames
from cgb.perception.base import Perception

if TYPE_CHECKING:
    from cgb.env.environment import GroundingEnv
    from cgb.frame import Frame


def wandering_route(start: Pose, sequence: list[Pose]) -> list[Pose]:
    """Sequence poses from the one nearest ``start`` (by position), onwards, wrapping round."""
    if not sequence:
        return []
    d = [float(np.linalg.norm(p.position - start.position)) for p in sequence]
    n = int(np.argmin(d))
    return sequence[n:] + sequence[:n]


def central_rotation_poses(start: Pose, views: int = 18, pitch_deg: float = -20.0) -> list[Pose]:
    """``views`` poses turning a full circle at ``start``'s position."""
    return [
        pose_from_yaw_pitch(start.position, start.yaw + 2 * math.pi * i / views, math.radians(pitch_deg))
        for i in range(views)
    ]


def _grounder_config(options: dict[str, Any]) -> GrounderConfig:
    keys = {f.name for f in dataclasses.fields(GrounderConfig)}
    unknown = set(options) - keys
    if unknown:
        raise ValueError(f"unknown method options {sorted(unknown)}; known: {sorted(keys)}")
    return GrounderConfig(**options)


class _GrounderBaseline:
    name = "baseline"

    def __init__(self, perception: Perception, **options: Any) -> None:
        self.perception = perception
        self.cfg = _grounder_config(options)

    def frames(self, env: GroundingEnv, trace: Trace) -> list[Frame]:  # pragma: no cover - abstract
        raise NotImplementedError

    def run(self, env: GroundingEnv) -> Prediction:
        trace = Trace()
        with trace.timed("gather_views"):  # observations (paid) or memory reads (free)
            frames = self.frames(env, trace)
        trace.log("observe", purpose=self.name, count=len(frames))
        return Prediction(ground_in_frames(self.perception, env.query, frames, trace, self.cfg), trace)


def _observe_all(env: GroundingEnv, poses: list[Pose]) -> list[Frame]:
    return [env.observe(p) for p in poses]


class WanderingGrounding(_GrounderBaseline):
    """WG: every frame of S_c's scan sequence is an observation."""

    name = "wg"

    def frames(self, env: GroundingEnv, trace: Trace) -> list[Frame]:
        return _observe_all(env, wandering_route(env.start_pose, list(env.sequence_poses)))


class CentralRotationGrounding(_GrounderBaseline):
    """CRG: 18 views of one turn at the start pose."""

    name = "crg"

    def frames(self, env: GroundingEnv, trace: Trace) -> list[Frame]:
        return _observe_all(env, central_rotation_poses(env.start_pose))


class MemoryOnlyGrounding(_GrounderBaseline):
    """MOG: memory frames only, no observation."""

    name = "mog"

    def frames(self, env: GroundingEnv, trace: Trace) -> list[Frame]:
        return [env.memory[i] for i in range(len(env.memory))]
