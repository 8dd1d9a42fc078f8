"""Exploration cost: actions, translation and rotation time along a trajectory.

A trajectory is the start pose followed by every observation pose in order.
C_a is the number of observations; C_trans sums the distance between
consecutive poses at 0.5 m/s (horizontal x-y distance by default, as the
paper's text says; ``horizontal=False`` gives the authors' code variant with
full 3D distance); C_rot sums the relative rotation angle between consecutive
poses at 1 rad/s; C_m = C_trans + C_rot. Memory access is free.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from cgb.geometry import Pose

TRANSLATION_SPEED = 0.5
"""Robot translation speed, metres per second."""
ROTATION_SPEED = 1.0
"""Robot rotation speed, radians per second."""


@dataclass(frozen=True)
class Cost:
    """Cost of one episode; times in seconds."""

    actions: int = 0
    """C_a: number of observations."""
    trans_s: float = 0.0
    """C_trans: translation time, seconds."""
    rot_s: float = 0.0
    """C_rot: rotation time, seconds."""
    total_s: float = field(init=False)
    """C_m = C_trans + C_rot, seconds."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "total_s", self.trans_s + self.rot_s)

    def __add__(self, other: Cost) -> Cost:
        return Cost(self.actions + other.actions, self.trans_s + other.trans_s, self.rot_s + other.rot_s)

    def to_dict(self) -> dict[str, float]:
        return {
            "actions": self.actions,
            "trans_s": self.trans_s,
            "rot_s": self.rot_s,
            "total_s": self.total_s,
        }


def rotation_between(a: np.ndarray, b: np.ndarray) -> float:
    """Angle (radians, in [0, pi]) of the relative rotation between (3, 3) rotations ``a`` and ``b``.

    The trace formula arccos((tr(a^T b) - 1) / 2) written as atan2(|vee(M - M^T)|, tr(M) - 1)
    with M = a^T b: the same angle, but accurate near 0 (where arccos loses half
    the digits) and never NaN from rounding.
    """
    m = a.T @ b
    v = np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])
    return float(math.atan2(float(np.linalg.norm(v)), float(np.trace(m)) - 1.0))


def step_cost(a: Pose, b: Pose, *, horizontal: bool = True) -> tuple[float, float]:
    """(distance in metres, angle in radians) of the move from pose ``a`` to pose ``b``."""
    d = b.position - a.position
    dist = float(math.hypot(d[0], d[1])) if horizontal else float(np.linalg.norm(d))
    return dist, rotation_between(a.rotation, b.rotation)


class CostMeter:
    """Accumulates cost as observation poses arrive (what ``GroundingEnv`` charges)."""

    def __init__(self, start: Pose, *, horizontal: bool = True) -> None:
        self._last = start
        self._horizontal = horizontal
        self._actions = 0
        self._dist = 0.0
        self._angle = 0.0

    def add(self, pose: Pose) -> Cost:
        """Charge one observation at ``pose``; returns the cost of this step alone."""
        dist, angle = step_cost(self._last, pose, horizontal=self._horizontal)
        self._last = pose
        self._actions += 1
        self._dist += dist
        self._angle += angle
        return Cost(1, dist / TRANSLATION_SPEED, angle / ROTATION_SPEED)

    @property
    def cost(self) -> Cost:
        """Cost so far."""
        return Cost(self._actions, self._dist / TRANSLATION_SPEED, self._angle / ROTATION_SPEED)

    @property
    def distance_m(self) -> float:
        """Distance travelled so far, metres."""
        return self._dist

    @property
    def angle_rad(self) -> float:
        """Total rotation so far, radians."""
        return self._angle


def trajectory_cost(start: Pose, observations: Sequence[Pose], *, horizontal: bool = True) -> Cost:
    """Cost of observing at ``observations`` in order, starting from ``start``."""
    meter = CostMeter(start, horizontal=horizontal)
    for p in observations:
        meter.add(p)
    return meter.cost
