"""The grounding environment and its cost accounting."""

from __future__ import annotations

from cgb.env.cost import Cost, CostMeter, rotation_between, step_cost, trajectory_cost
from cgb.env.environment import (
    BudgetExceeded,
    EpisodeOver,
    GroundingEnv,
    default_start_pose,
    validate_pose,
)

__all__ = [
    "BudgetExceeded",
    "Cost",
    "CostMeter",
    "EpisodeOver",
    "GroundingEnv",
    "default_start_pose",
    "rotation_between",
    "step_cost",
    "trajectory_cost",
    "validate_pose",
]
