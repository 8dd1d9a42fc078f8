"""The agent side of one episode, shared by MCG and CAG: ``EpisodeContext`` and its opening.

``open_context`` takes the steps both agents open with: the query analysis
(target class, anchor classes, relation), the frames treated as memory (the
environment's, or what an agent puts in their place), free space from them
(``cgb.methods.space``), and the classification of the query (verifiable in
one view or not, which way to search). The context then carries what the
agent's modules share (the query's classes, the free space, the trace) and
the two things every module does: ``look`` (paid observations, logged) and
``ask`` (the VLM, re-asked with feedback, its usage and time counted under a
module name; ``ask(q)`` returns ``q``'s own answer type). Each agent keeps its
own config; the context holds only the detection / VLM settings they share
(``GrounderConfig``) and the views per step of a scan with early stop.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from cgb.frame import Frame
from cgb.geometry import Pose
from cgb.methods.base import Trace
from cgb.methods.grounder import GrounderConfig, analyse_query, image_ids
from cgb.methods.space import FreeSpace
from cgb.perception.base import Perception
from cgb.perception.questions import (
    A,
    Direction,
    ImageQuestion,
    QueryAnalysisAnswer,
    QueryClassification,
    Question,
    RelationParsing,
    ask_with_feedback,
)

if TYPE_CHECKING:
    from cgb.env.environment import GroundingEnv


@dataclass
class EpisodeContext:
    """What an agent's modules share in one episode (the agent side; the evaluator's is elsewhere)."""

    env: GroundingEnv
    perception: Perception
    grounder: GrounderConfig
    """Detection and VLM retry settings (the agent's own config holds them)."""
    trace: Trace
    memory: list[Frame]
    """The frames the agent treats as memory (the env's memory, or views taken in its place)."""
    space: FreeSpace | None
    """Free space as memory shows it (None when memory shows too little of the room)."""
    analysis: QueryAnalysisAnswer
    scan_batch: int = 5
    """Views per step of a scan with early stop (OSS for the anchor): ask after each batch."""
    query: str = ""
    target_class: str = ""
    anchor_class: str = ""
    anchor_classes: list[str] = field(default_factory=list)
    direction: Direction = "near"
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
        self.verifiable = bool(cls.valid and cls.verifiable)
        rel = self.ask(RelationParsing(query=self.query), "relation_parsing")
        self.direction = rel.direction if rel.valid else "near"
        self.trace.log("classification", verifiable=self.verifiable, direction=self.direction)

    def ask(self, question: Question[A], module: str) -> A:
        """Ask the VLM with feedback retries, counting usage and time under ``module``."""
        with self.trace.timed(module):
            ans = ask_with_feedback(self.perception.vlm, question, self.grounder.max_tries)
        self.trace.add_usage(ans)
        return ans


def open_context(env: GroundingEnv, perception: Perception, grounder: GrounderConfig, trace: Trace, *,
                 scan_batch: int, memory: Callable[[], list[Frame]] | None = None) -> EpisodeContext | None:
    """The opening both agents share: analyse the query, take the memory frames (``memory()``,
    called after the analysis, when the agent puts other frames in memory's place; else the
    environment's), estimate free space from them and classify the query. None when the query
    analysis gave no target class (the agent answers nothing)."""
    analysis = analyse_query(perception, env.query, trace)
    if analysis is None:
        return None
    frames = memory() if memory is not None else [env.memory[i] for i in range(len(env.memory))]
    try:  # the stored memory's view (not a list) carries the token that shares the map
        space = FreeSpace.of_memory(env.memory if memory is None else frames)
    except ValueError:
        space = None
    ep = EpisodeContext(
        env=env, perception=perception, grounder=grounder, trace=trace, memory=frames, space=space,
        analysis=analysis, scan_batch=scan_batch, query=env.query, target_class=analysis.target_class,
        anchor_class=(analysis.anchor_classes or [""])[0], anchor_classes=list(analysis.anchor_classes),
    )
    ep.classify()
    return ep


def ids_of(frames: list[Frame]) -> list[int]:
    """Image ids for a question (the frames' own ids when unique)."""
    return image_ids(frames)


def frame_by_id(question: ImageQuestion, image_id: int | None) -> Frame | None:
    """The frame of ``question`` shown with ``image_id``."""
    if image_id is None or image_id not in question.image_ids:
        return None
    return question.images[question.image_ids.index(image_id)]
