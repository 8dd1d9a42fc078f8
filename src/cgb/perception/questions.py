"""Typed VLM questions and answers: one pair per VLM step of MCG and VLM-Grounder.

A question carries the semantic content of a step (the query, classes, the
frames to look at with the ids drawn on them); how it becomes a prompt is a
backend's business (``cgb.perception.prompts`` for chat models, the oracle reads
the frames directly). Every answer says whether it is ``valid``; an invalid
answer (unparseable JSON, an id that was not shown) carries ``error``, which
``ask_with_feedback`` sends back as feedback on the next try.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import ClassVar, Generic, Literal, Protocol, TypeVar, runtime_checkable

import numpy as np

from cgb.frame import Frame
from cgb.perception.detections import Detections2D

Direction = Literal["up", "down", "near", "far", "between"]
DIRECTIONS: tuple[str, ...] = ("up", "down", "near", "far", "between")


@dataclass(frozen=True, kw_only=True)
class Usage:
    """Token usage and price of one VLM call, or of several summed with ``+`` (``sum`` starts from
    ``NO_USAGE``)."""

    prompt_tokens: int = 0
    completion_tokens: int = 0
    cost_usd: float = 0.0
    cached: bool = False
    """True when the answer came from the response cache (no request sent); of a sum: the last one's."""
    calls: int = 1

    def __add__(self, other: Usage) -> Usage:
        if not isinstance(other, Usage):
            return NotImplemented
        return Usage(prompt_tokens=self.prompt_tokens + other.prompt_tokens,
                     completion_tokens=self.completion_tokens + other.completion_tokens,
                     cost_usd=self.cost_usd + other.cost_usd, cached=other.cached, calls=self.calls + other.calls)

    @staticmethod
    def of(answer: object) -> Usage:
        """What an answer cost: its ``usage``, or one call of unknown tokens when it carries none."""
        u = getattr(answer, "usage", None)
        return u if isinstance(u, Usage) else Usage()


NO_USAGE = Usage(calls=0)
"""Nothing spent: the start of a sum."""


@dataclass(kw_only=True)
class Answer:
    """Base of every answer."""

    valid: bool = True
    """False when the model's output could not be used."""
    error: str | None = None
    """Why the answer is invalid, phrased as feedback for a re-ask."""
    raw: str = ""
    """The model's raw text (empty for the oracle)."""
    usage: Usage | None = None


A = TypeVar("A", bound=Answer)
"""The answer type of a question: ``Question[A]`` is answered by an ``A`` (``ask(q)`` returns one)."""


@dataclass(kw_only=True)
class Question(Generic[A]):
    """Base of every question; ``Question[SomeAnswer]`` is answered by a ``SomeAnswer``."""

    kind: ClassVar[str] = "question"
    answer_type: ClassVar[type[Answer]] = Answer
    feedback: str | None = None
    """Feedback from a previous invalid answer, shown to the model on a re-ask."""
    repeat: int = 0
    """Ensemble member index: asking the same question with another ``repeat`` is a distinct
    call (its own response-cache entry, its own oracle noise draw)."""


@dataclass(kw_only=True)
class ImageQuestion(Question[A]):
    """A question over a set of frames, each shown with an integer id."""

    images: list[Frame]
    """Frames to show (memory frames or observations)."""
    image_ids: list[int]
    """Id drawn on each frame, same order as ``images``."""

    def __post_init__(self) -> None:
        if len(self.images) != len(self.image_ids):
            raise ValueError(f"{self.kind}: {len(self.images)} images but {len(self.image_ids)} ids")


# --- answers ---------------------------------------------------------------


@dataclass(kw_only=True)
class QueryAnalysisAnswer(Answer):
    target_class: str = ""
    anchor_classes: list[str] = field(default_factory=list)
    relation: str = ""
    """The relation as a phrase, e.g. "closest to", "on", "between"."""
    conditions: list[str] = field(default_factory=list)
    """Other attributes the query states (colour, size, ...)."""


@dataclass(kw_only=True)
class ClassificationAnswer(Answer):
    verifiable: bool = False


@dataclass(kw_only=True)
class UnverifiableRetrievalAnswer(Answer):
    anchor_image_ids: list[int] = field(default_factory=list)
    """Up to 3 ids of memory images that best show the anchor, best first."""
    target_class_image_id: int | None = None
    """The memory image that shows an object of the target class most clearly."""


@dataclass(kw_only=True)
class VerifiableRetrievalAnswer(Answer):
    found: bool = False
    """True when one image shows target and anchor in the queried relation."""
    target_image_id: int | None = None
    anchor_image_id: int | None = None
    description: str = ""
    target_class_image_id: int | None = None


@dataclass(kw_only=True)
class ImageChoiceAnswer(Answer):
    image_id: int | None = None
    """Chosen id, or None when no image fits."""
    found: bool = False
    reason: str = ""
    description: str = ""
    """The model's description of the chosen object (appearance and place in the image)."""


@dataclass(kw_only=True)
class RelationParsingAnswer(Answer):
    direction: Direction = "near"
    """One of ``DIRECTIONS``."""


@dataclass(kw_only=True)
class CompareAnswer(Answer):
    same_position: bool = False
    """True when the object is at the same place in both images."""


@dataclass(kw_only=True)
class FallbackAnswer(Answer):
    image_id: int | None = None
    match: Literal["query", "class", "none"] = "none"
    """'query' if the image fits the whole query, 'class' if it only shows the class."""


@dataclass(kw_only=True)
class GoodViewsAnswer(Answer):
    image_ids: list[int] = field(default_factory=list)
    """Up to 4 ids, best first."""


@dataclass(kw_only=True)
class BoxChoiceAnswer(Answer):
    box_index: int | None = None
    """Index into the question's detections, or None when none is the target."""


@dataclass(kw_only=True)
class SizeLimitAnswer(Answer):
    large: bool = False
    """The object is large (bed, sofa, cabinet ...): its views may not overlap well."""
    cut_off: bool = False
    """The object is cut by the image border."""


@dataclass(kw_only=True)
class CategoryJudgeAnswer(Answer):
    matching: list[str] = field(default_factory=list)
    """Candidate labels that name the same kind of object as the query's class."""


# --- questions -----------------------------------------------------------------


@dataclass(kw_only=True)
class QueryAnalysis(Question[QueryAnalysisAnswer]):
    """Split the query into target class, anchor class(es), relation and conditions."""

    kind: ClassVar[str] = "query_analysis"
    answer_type: ClassVar[type[Answer]] = QueryAnalysisAnswer
    query: str


@dataclass(kw_only=True)
class QueryClassification(Question[ClassificationAnswer]):
    """Verifiable (support, vertical: checkable in one view) or not (proximity, between)."""

    kind: ClassVar[str] = "query_classification"
    answer_type: ClassVar[type[Answer]] = ClassificationAnswer
    query: str


@dataclass(kw_only=True)
class UnverifiableRetrieval(ImageQuestion[UnverifiableRetrievalAnswer]):
    """Memory retrieval for unverifiable queries: best anchor images + clearest target-class image."""

    kind: ClassVar[str] = "memory_retrieval_unverifiable"
    answer_type: ClassVar[type[Answer]] = UnverifiableRetrievalAnswer
    query: str
    target_class: str
    anchor_class: str


@dataclass(kw_only=True)
class VerifiableRetrieval(ImageQuestion[VerifiableRetrievalAnswer]):
    """Memory retrieval for verifiable queries: an image satisfying the query, target and anchor images."""

    kind: ClassVar[str] = "memory_retrieval_verifiable"
    answer_type: ClassVar[type[Answer]] = VerifiableRetrievalAnswer
    query: str
    target_class: str
    anchor_class: str


@dataclass(kw_only=True)
class OSSSelection(ImageQuestion[ImageChoiceAnswer]):
    """Choose among OSS views: the target fitting the query, or the anchor (``seek``)."""

    kind: ClassVar[str] = "oss_selection"
    answer_type: ClassVar[type[Answer]] = ImageChoiceAnswer
    query: str
    target_class: str
    anchor_class: str
    seek: Literal["target", "anchor"] = "target"


@dataclass(kw_only=True)
class RelationParsing(Question[RelationParsingAnswer]):
    """Map the query's relation to a search direction: up, down, near, far, between."""

    kind: ClassVar[str] = "relation_parsing"
    answer_type: ClassVar[type[Answer]] = RelationParsingAnswer
    query: str


@dataclass(kw_only=True)
class SRASTargetChoice(ImageQuestion[ImageChoiceAnswer]):
    """Choose the SRAS view that shows the target as the query describes it."""

    kind: ClassVar[str] = "sras_target_choice"
    answer_type: ClassVar[type[Answer]] = ImageChoiceAnswer
    query: str
    target_class: str
    anchor_class: str


@dataclass(kw_only=True)
class Compare(Question[CompareAnswer]):
    """Is the object at the same position in two images taken from one pose?"""

    kind: ClassVar[str] = "compare"
    answer_type: ClassVar[type[Answer]] = CompareAnswer
    object_class: str
    before: Frame
    """The memory image (previous scan)."""
    after: Frame
    """The observation at the same pose today."""


@dataclass(kw_only=True)
class FallbackChoice(ImageQuestion[FallbackAnswer]):
    """Fallback: an image fitting the query, else one showing the target class."""

    kind: ClassVar[str] = "fallback"
    answer_type: ClassVar[type[Answer]] = FallbackAnswer
    query: str
    target_class: str


@dataclass(kw_only=True)
class GoodViews(ImageQuestion[GoodViewsAnswer]):
    """Pick up to 4 views that show the object at ``target_point`` well."""

    kind: ClassVar[str] = "good_views"
    answer_type: ClassVar[type[Answer]] = GoodViewsAnswer
    target_class: str
    target_point: np.ndarray | None = None
    """(3,) world point the ring looks at (centre of the reference cloud), metres."""
    max_views: int = 4
    reference: Frame | None = None
    """The image in which the object was found, shown first with ``reference_box`` drawn."""
    reference_box: np.ndarray | None = None
    """(4,) xyxy pixels of the object in ``reference``."""


@dataclass(kw_only=True)
class BoxChoice(Question[BoxChoiceAnswer]):
    """Which numbered detection box on the image is the target?"""

    kind: ClassVar[str] = "box_choice"
    answer_type: ClassVar[type[Answer]] = BoxChoiceAnswer
    query: str
    target_class: str
    image: Frame
    detections: Detections2D
    anchor_class: str = ""
    description: str = ""
    """Description of the target from the step that chose the image (colour, place in the image)."""


@dataclass(kw_only=True)
class SizeLimit(Question[SizeLimitAnswer]):
    """Is the boxed object large, or cut off by the image border?"""

    kind: ClassVar[str] = "size_limit"
    answer_type: ClassVar[type[Answer]] = SizeLimitAnswer
    target_class: str
    image: Frame
    box: np.ndarray
    """(4,) xyxy pixels of the object."""


@dataclass(kw_only=True)
class ImageSelection(ImageQuestion[ImageChoiceAnswer]):
    """VLM-Grounder: the image in which the query's target is seen best."""

    kind: ClassVar[str] = "image_selection"
    answer_type: ClassVar[type[Answer]] = ImageChoiceAnswer
    query: str
    target_class: str
    anchor_classes: list[str] = field(default_factory=list)


@dataclass(kw_only=True)
class CategoryJudge(Question[CategoryJudgeAnswer]):
    """Which candidate labels (e.g. detector phrases) name the query's class?"""

    kind: ClassVar[str] = "category_judge"
    answer_type: ClassVar[type[Answer]] = CategoryJudgeAnswer
    target_class: str
    candidates: list[str]


ALL_QUESTIONS: tuple[type[Question], ...] = (
    QueryAnalysis,
    QueryClassification,
    UnverifiableRetrieval,
    VerifiableRetrieval,
    OSSSelection,
    RelationParsing,
    SRASTargetChoice,
    Compare,
    FallbackChoice,
    GoodViews,
    BoxChoice,
    SizeLimit,
    ImageSelection,
    CategoryJudge,
)


class VLMError(RuntimeError):
    """A VLM backend could not answer at all (authentication, retries exhausted, bad request).

    Distinct from an invalid answer, which callers re-ask with feedback; runners
    record it as a per-sample failure. Messages never contain API keys.
    """


@runtime_checkable
class VisionLanguageModel(Protocol):
    """Anything that answers typed questions."""

    name: str
    """Names the model and its settings in results (e.g. ``openai:gpt-4.1/high``)."""

    def ask(self, question: Question[A]) -> A: ...


def ask_with_feedback(vlm: VisionLanguageModel, question: Question[A], max_tries: int = 3) -> A:
    """Ask; while the answer is invalid, re-ask with its error as feedback (at most ``max_tries``).

    Returns the last answer (which may still be invalid). Usage is summed over tries.
    """
    answer = vlm.ask(question)
    total = NO_USAGE
    for attempt in range(max_tries):
        if attempt:
            question = replace(question, feedback=answer.error)
            answer = vlm.ask(question)
        if answer.usage is not None:
            total = total + answer.usage
        if answer.valid:
            break
    answer.usage = total
    return answer
