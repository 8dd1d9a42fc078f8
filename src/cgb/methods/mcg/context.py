"""One MCG episode's shared state, and the helpers its modules use to look and ask."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from cgb.frame import Frame
from cgb.geometry import Pose
from cgb.methods.base import Trace
from cgb.methods.grounder import GrounderConfig, image_ids
from cgb.methods.mcg.space import FreeSpace
from cgb.perception.base import Perception
from cgb.perception.questions import (
    Answer,
    ImageQuestion,
    QueryClassification,
    Question,
    RelationParsing,
    ask_with_feedback,
)

if TYPE_CHECKING:
    from cgb.env.environment import GroundingEnv


@dataclass
class MCGConfig:
    """Mem-ChangingGrounder settings and ablation switches."""

    use_memory: bool = True
    """False = the "without memory" ablation: memory is replaced by views taken along
    Wandering's route (paid observations), then the same pipeline runs."""
    use_fallback: bool = True
    """False = the "without fallback" ablation."""
    projection: str = "ring+filter"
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
    ring: str = "free-space"
    """Ring poses of the multi-view projection: 'free-space' pulls a pose that falls outside the
    remembered free space toward the target (dropping it when no free spot is found, so small
    rooms keep 8-10 of 16 views); 'paper' keeps all 16 poses of the paper's ring, rendering
    whatever they see (inside furniture or beyond a wall)."""
    grounder: GrounderConfig = field(default_factory=GrounderConfig)
    """Detection and VLM retry settings shared with VLM-Grounder."""

    def __post_init__(self) -> None:
        if self.projection not in ("single", "ring", "ring+filter"):
            raise ValueError(f"MCGConfig.projection: expected single|ring|ring+filter, got {self.projection!r}")
        if self.ring not in ("free-space", "paper"):
            raise ValueError(f"MCGConfig.ring: expected free-space|paper, got {self.ring!r}")


@dataclass
class Episode:
    """State of one MCG run on one sample."""

    env: GroundingEnv
    perception: Perception
    cfg: MCGConfig
    trace: Trace
    memory: list[Frame]
    """The frames MCG treats as memory (the env's memory, or Wandering views in the ablation)."""
    space: FreeSpace | None
    query: str = ""
    target_class: str = ""
    anchor_class: str = ""
    anchor_classes: list[str] = field(default_factory=list)
    direction: str = "near"
    verifiable: bool = False
    description: str = ""
    """What the step that chose the target image said about the target (appearance, place in
    the image); passed on to the box choice, as VLM-Grounder does."""

    @property
    def room_centre(self) -> np.ndarray | None:
        return None if self.space is None else self.space.centre

    def centre_pose(self) -> Pose:
        """The start pose moved to the remembered room centre (heading kept)."""
        start = self.env.start_pose
        if self.space is None:
            return start
        c = self.space.make_valid(np.r_[self.space.centre, start.position[2]])
        return start.moved_to(c)

    def look(self, poses: list[Pose], module: str) -> list[Frame]:
        """Observe ``poses`` in order (each one paid for)."""
        with self.trace.timed(f"observe:{module}"):
            frames = [self.env.observe(p) for p in poses]
        self.trace.log("observe", purpose=module, count=len(poses))
        return frames

    def classify(self) -> None:
        """Ask whether the query is verifiable in one view and which way to search (MCG's steps)."""
        cls = self.ask(QueryClassification(query=self.query), "query_classification")
        self.verifiable = bool(cls.valid and cls.verifiable)  # type: ignore[attr-defined]
        rel = self.ask(RelationParsing(query=self.query), "relation_parsing")
        self.direction = rel.direction if rel.valid else "near"  # type: ignore[attr-defined]
        self.trace.log("classification", verifiable=self.verifiable, direction=self.direction)

    def ask(self, question: Question, module: str) -> Answer:
        """Ask the VLM with feedback retries, counting usage and time under ``module``."""
        with self.trace.timed(module):
            ans = ask_with_feedback(self.perception.vlm, question, self.cfg.grounder.max_tries)
        self.trace.add_usage(ans)
        return ans


def ids_of(frames: list[Frame]) -> list[int]:
    """Image ids for a question (the frames' own ids when unique)."""
    return image_ids(frames)


def frame_by_id(question: ImageQuestion, image_id: int | None) -> Frame | None:
    """The frame of ``question`` shown with ``image_id``."""
    if image_id is None or image_id not in question.image_ids:
        return None
    return question.images[question.image_ids.index(image_id)]
