"""The oracle's reading of text: category names and templated queries.

Category names are compared after normalisation: the benchmark's own label
merging (``cgb.scenes.categories.lookup``: "couch" -> "sofa", "chairs" ->
"chair"); names it does not know are lower-cased, punctuation removed, spaces
collapsed and the last word made singular ("shelves" -> "shelf").

Queries are the benchmark's templated utterances ("the chair closest to the
table", "the lamp between the bed and the sofa"). The relation is the longest
phrase of ``RELATION_PHRASES`` found as whole words (ties: the leftmost); the
target is the text before it, the anchor(s) the text after it ("X and Y" for
between), with articles and "that is / which is" removed. A query with no
relation phrase, or with an empty target or anchor, does not parse.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache

from cgb.benchmark.record import RELATION_PHRASES, VERIFIABLE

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

#: Categories the size-limit question treats as large, besides the benchmark's
#: ``cgb.scenes.categories.LARGE_CATEGORIES`` (the paper's limit prompt names
#: beds, sofas, closets, cabinets, shelves).
LOCAL_LARGE_CATEGORIES: frozenset[str] = frozenset(
    {
        "bed", "sofa", "couch", "closet", "wardrobe", "cabinet", "kitchen cabinet", "shelf", "bookshelf",
        "table", "desk", "counter", "kitchen counter", "refrigerator", "fridge", "bathtub", "shower",
        "dresser", "commode", "sideboard", "piano", "fireplace", "radiator", "door", "window", "curtain",
        "whiteboard", "tv stand", "stand", "washing machine", "stove", "oven", "armchair",
    }
)  # fmt: skip

_ARTICLES = {"the", "a", "an", "this", "that", "find", "locate"}
_TRAILERS = ("that is", "which is", "that are", "which are", "is", "are")


def _load_categories() -> tuple[Callable[[str], str | None] | None, frozenset[str]]:
    try:
        from cgb.scenes import categories  # label knowledge only: no scene data
    except ModuleNotFoundError as e:  # pragma: no cover - depends on the checkout
        if e.name != "cgb.scenes.categories":
            raise
        return None, frozenset()
    return categories.lookup, frozenset(categories.LARGE_CATEGORIES)


_LOOKUP, _BENCHMARK_LARGE = _load_categories()


def _singular(word: str) -> str:
    if len(word) <= 3 or word.endswith(("ss", "us", "is")):
        return word
    if word.endswith("ves") and len(word) > 4:
        return word[:-3] + "f"
    if word.endswith("ies"):
        return word[:-3] + "y"
    if word.endswith(("xes", "ches", "shes", "sses")):
        return word[:-2]
    if word.endswith("s"):
        return word[:-1]
    return word


def basic_normalize(name: str) -> str:
    """Lower case, punctuation to spaces, single spaces, singular last word."""
    words = re.sub(r"[^a-z0-9]+", " ", name.lower()).split()
    if not words:
        return ""
    words[-1] = _singular(words[-1])
    return " ".join(words)


@lru_cache(maxsize=4096)
def normalize_category(name: str) -> str:
    """The name a category is compared by (see the module docstring)."""
    merged = _LOOKUP(name) if _LOOKUP is not None else None
    return basic_normalize(merged if merged else name)


def same_category(a: str, b: str) -> bool:
    """True when two names denote the same category after normalisation."""
    na, nb = normalize_category(a), normalize_category(b)
    return bool(na) and na == nb


def is_large_category(name: str) -> bool:
    """True for categories whose objects are large (beds, sofas, cabinets, ...)."""
    return normalize_category(name) in _large_set()


@lru_cache(maxsize=1)
def _large_set() -> frozenset[str]:
    return frozenset(normalize_category(c) for c in _BENCHMARK_LARGE | LOCAL_LARGE_CATEGORIES)


@dataclass(frozen=True)
class ParsedQuery:
    """A templated query split into its parts."""

    target: str
    """Target class as written (e.g. "office chair")."""
    anchors: list[str] = field(default_factory=list)
    """Anchor class(es) as written; two for between."""
    relation: str = ""
    """Fine relation name, one of ``RELATIONS``."""
    phrase: str = ""
    """The relation words found in the query (e.g. "closest to")."""

    @property
    def verifiable(self) -> bool:
        return VERIFIABLE[self.relation]

    @property
    def direction(self) -> str:
        return DIRECTION_OF[self.relation]


def _strip_noun_phrase(text: str) -> str:
    words = text.split()
    while words and words[0] in _ARTICLES:
        words = words[1:]
    s = " ".join(words)
    for t in _TRAILERS:
        if s == t:
            return ""
        if s.endswith(" " + t):
            s = s[: -len(t) - 1]
            break
    return s.strip()


def parse_query(query: str) -> ParsedQuery | None:
    """Parse a templated utterance; None when it does not follow the templates."""
    text = " ".join(re.sub(r"[^a-z0-9 ]+", " ", query.lower()).split())
    best: tuple[int, int, str, str] | None = None  # (-len, start, relation, phrase)
    for relation, phrases in RELATION_PHRASES.items():
        for phrase in phrases:
            for m in re.finditer(rf"\b{re.escape(phrase)}\b", text):
                key = (-len(phrase), m.start(), relation, phrase)
                if best is None or key < best:
                    best = key
    if best is None:
        return None
    _, start, relation, phrase = best
    target = _strip_noun_phrase(text[:start])
    rest = text[start + len(phrase) :].strip()
    if relation == "between":
        parts = re.split(r"\band\b", rest, maxsplit=1)
        anchors = [_strip_noun_phrase(p) for p in parts]
        if len(anchors) != 2:
            return None
    else:
        anchors = [_strip_noun_phrase(rest)]
    if not target or not all(anchors):
        return None
    return ParsedQuery(target=target, anchors=anchors, relation=relation, phrase=phrase)
