"""The oracle's answers to the text-only questions, and its notion of a large object.

- QueryAnalysis: ``cgb.perception.query.parse_query`` (Sr3D phrasings and
  variants): target class, anchor class(es), the relation phrase and the
  describing words as conditions. No target class -> invalid answer.
- QueryClassification: verifiable = a support or vertical relation (the paper:
  checkable in one view of target and anchor); proximity and between are not.
- RelationParsing: supported_by / above -> up, supporting / below -> down,
  closest -> near, farthest -> far, between -> between.
- CategoryJudge: the candidates that name the same category as the target
  (``same_category``: the benchmark's label merge, else the head noun).

Category names come from the label map the oracle is given; names are
compared with ``cgb.perception.query.same_category``.
"""

from __future__ import annotations

from functools import lru_cache

from cgb.perception import questions as q
from cgb.perception.query import ParsedQuery, normalize_category, parse_query, same_category
from cgb.scenes.categories import LARGE_CATEGORIES  # label knowledge only

#: Relation -> the search direction of MCG's relation parsing.
DIRECTION_OF: dict[str, str] = {
    "supported_by": "up",
    "above": "up",
    "supporting": "down",
    "below": "down",
    "closest": "near",
    "farthest": "far",
    "between": "between",
}

#: Relations checkable in one view of target and anchor.
VERIFIABLE_RELATIONS = frozenset({"supported_by", "supporting", "above", "below"})

#: Categories the size-limit question treats as large (the paper's limit prompt names
#: beds, sofas, closets, cabinets, shelves), besides the benchmark's large categories.
LOCAL_LARGE_CATEGORIES: frozenset[str] = frozenset(
    {
        "bed", "sofa", "couch", "closet", "wardrobe", "cabinet", "kitchen cabinet", "shelf", "bookshelf",
        "table", "desk", "counter", "kitchen counter", "refrigerator", "fridge", "bathtub", "shower",
        "dresser", "commode", "sideboard", "piano", "fireplace", "radiator", "door", "window", "curtain",
        "whiteboard", "tv stand", "stand", "washing machine", "stove", "oven", "armchair",
    }
)  # fmt: skip

_UNPARSED = "the query names no target class; expected e.g. 'the <target> that is <relation> the <anchor>'"


def _benchmark_large() -> frozenset[str]:
    return frozenset(LARGE_CATEGORIES)


@lru_cache(maxsize=1)
def _large_set() -> frozenset[str]:
    return frozenset(normalize_category(c) for c in _benchmark_large() | LOCAL_LARGE_CATEGORIES)


def is_large_category(name: str) -> bool:
    """True for categories whose objects are large (beds, sofas, cabinets, ...)."""
    return normalize_category(name) in _large_set()


def query_analysis(question: q.QueryAnalysis) -> q.QueryAnalysisAnswer:
    parsed = parse_query(question.query)
    if parsed is None:
        return q.QueryAnalysisAnswer(valid=False, error=_UNPARSED)
    return q.QueryAnalysisAnswer(
        target_class=parsed.target, anchor_classes=list(parsed.anchors), relation=parsed.phrase,
        conditions=list(parsed.conditions),
    )


def classification(question: q.QueryClassification) -> q.ClassificationAnswer:
    parsed = parse_query(question.query)
    return q.ClassificationAnswer(verifiable=bool(parsed and parsed.relation in VERIFIABLE_RELATIONS))


def relation_parsing(question: q.RelationParsing) -> q.RelationParsingAnswer:
    parsed = parse_query(question.query)
    if parsed is None or parsed.relation is None:
        return q.RelationParsingAnswer(valid=False, error="no spatial relation found in the query")
    return q.RelationParsingAnswer(direction=DIRECTION_OF[parsed.relation])


def category_judge(question: q.CategoryJudge) -> q.CategoryJudgeAnswer:
    return q.CategoryJudgeAnswer(matching=[c for c in question.candidates if same_category(c, question.target_class)])


__all__ = [
    "DIRECTION_OF",
    "VERIFIABLE_RELATIONS",
    "ParsedQuery",
    "category_judge",
    "classification",
    "is_large_category",
    "normalize_category",
    "parse_query",
    "query_analysis",
    "relation_parsing",
    "same_category",
]
