"""Mem-ChangingGrounder's settings and ablation switches (``--method-option``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, get_args

from cgb.methods.grounder import GrounderConfig

Projection = Literal["single", "ring", "ring+filter"]
Ring = Literal["free-space", "paper"]


@dataclass
class MCGConfig:
    """Mem-ChangingGrounder settings and ablation switches."""

    use_memory: bool = True
    """False = the "without memory" ablation: memory is replaced by views taken along
    Wandering's route (paid observations), then the same pipeline runs."""
    use_fallback: bool = True
    """False = the "without fallback" ablation."""
    projection: Projection = "ring+filter"
    """Multi-view projection: 'single' (reference view only), 'ring' (+ ring scan),
    'ring+filter' (+ good-view choice, distance gate and volume filtering)."""
    oss_early_stop_every: int = 5
    """When OSS seeks the anchor, ask the VLM after every this many views and stop once found."""
    no_memory_stride: int = 2
    """Without memory: observe every this-many-th pose of the Wandering route."""
    gate_distance: float = 0.25
    """Ring candidates must lie within this distance (m) of the reference centre unless large/cut off."""
    volume_ratio: float = 2.2
    """Drop leading ring clouds whose box volume is >= this times the next one's."""
    ring: Ring = "free-space"
    """Ring poses of the multi-view projection: 'free-space' pulls a pose that falls outside the
    remembered free space toward the target (dropping it when no free spot is found, so small
    rooms keep 8-10 of 16 views); 'paper' keeps all 16 poses of the paper's ring, rendering
    whatever they see (inside furniture or beyond a wall)."""
    grounder: GrounderConfig = field(default_factory=GrounderConfig)
    """Detection and VLM retry settings shared with VLM-Grounder."""

    def __post_init__(self) -> None:
        if self.projection not in get_args(Projection):
            raise ValueError(f"MCGConfig.projection: expected single|ring|ring+filter, got {self.projection!r}")
        if self.ring not in get_args(Ring):
            raise ValueError(f"MCGConfig.ring: expected free-space|paper, got {self.ring!r}")
