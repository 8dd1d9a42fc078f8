"""Reading referring queries: target class, anchor class(es) and spatial relation.

``parse_query(utterance)`` reads the phrasings of ReferIt3D's Sr3D templates
and common variants of them, as a reader of English would, without knowing
which generator wrote the query:

- an optional request verb ("find", "choose", "select", "pick", "locate", ...)
  and determiners are dropped;
- ``<target> [that|which is|are] [located] <relation> <anchor>``, the relation
  being one of ``PHRASES`` (the longest phrase at the earliest position where
  the split leaves a target and an anchor);
- ``between <A> and <B>`` (also "in the middle of", "in the center of") gives
  two anchors;
- ``<target> with a <anchor> on top [of it | of them]``, ``... on its top``,
  ``<target> that has a <anchor> on it`` mean the target supports the anchor;
- the other word order: ``<relation> the <anchor>, <verb> the <target>``, and
  ``the <target> that the <anchor> is <relation>`` (the relation read from the
  anchor's side: "the table that the lamp is on" is a table supporting a lamp);
- "of the chairs, pick the one near the door" takes its class from the
  ``of``/``from`` phrase.

A noun phrase is split into its class and the words describing it: the
longest trailing run of words that the category table knows
(``cgb.scenes.categories``, label knowledge only) is the class, extended
to the left by words that are not descriptive (``MODIFIERS``: colours, sizes,
materials, ...), so "big brown end table" gives class "end table" and
conditions ["big", "brown"]. Names are returned lower-cased as written
(plurals kept: "kitchen cabinets"); ``same_category`` compares them through
the category merge.

The phrase table is written from the Sr3D template file (ReferIt3D,
``references_to_human_language.json``: "on top of/on/lying on", "supporting",
"above/over", "below/under/beneath/underneath", "farthest from/far from/far
away from", "closer to/close to/near", "next to", "beside", "between", "in the
middle of", "in the center of") and extended with variants readers use.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache

from cgb.scenes import categories  # label knowledge only: no scene data

#: Fine relation names the parser returns (ReferIt3D / Sr3D minus allocentric).
RELATIONS = ("closest", "farthest", "above", "below", "supported_by", "supporting", "between")

#: Relation -> the phrases (whole words) that name it.
PHRASES: dict[str, tuple[str, ...]] = {
    "supported_by": (
        "on top of", "on the top of", "on", "onto", "upon", "lying on", "lying on top of", "placed on",
        "placed on top of", "sitting on", "sitting on top of", "resting on", "standing on", "set on",
        "put on", "located on", "lies on", "sits on", "rests on", "stands on", "supported by",
        "held up by", "lying upon", "placed upon",
    ),
    "supporting": (
        "supporting", "supports", "support", "holding up", "holds up", "hold up", "under and supporting",
        "beneath and supporting", "carrying", "carries", "holding", "holds",
    ),
    "above": ("above", "over", "hanging above", "hanging over", "right above", "directly above",
              "mounted above", "higher than"),
    "below": ("below", "under", "underneath", "beneath", "right under", "directly below",
              "directly under", "right below", "lower than"),
    "closest": (
        "closest to", "nearest to", "closest", "nearest", "closer to", "close to", "near", "near to",
        "next to", "beside", "by the side of", "adjacent to", "nearby", "close by",
    ),
    "farthest": (
        "farthest from", "furthest from", "farthest away from", "furthest away from", "far from",
        "far away from", "farther from", "further from", "farther away from", "further away from",
        "most distant from", "farthest", "furthest",
    ),
    "between": ("between", "in between", "in the middle of", "in the center of", "in the centre of",
                "halfway between", "midway between"),
}  # fmt: skip

#: The relation as seen from the anchor's side ("A is on T" = "T supports A").
INVERSE = {
    "supported_by": "supporting", "supporting": "supported_by", "above": "below", "below": "above",
    "closest": "closest", "farthest": "farthest",
}  # fmt: skip

#: Request verbs and politeness words that may open a query.
LEADING = frozenset(
    "find choose select pick locate identify show point get spot give grab look detect please "
    "out to at for me us can you could would the a an this that these those some one of".split()
)
#: Words that may link a noun phrase to its relation ("that is located near").
LINKING = frozenset(
    "that which who where is are was were be being it its sits stands lies located positioned "
    "situated found placed standing sitting lying the a an one ones".split()
)
#: Words that describe an object rather than name its class.
MODIFIERS = frozenset(
    """white black brown red blue green grey gray yellow orange pink purple beige golden gold silver
    wooden wood metal metallic plastic glass leather fabric marble stone steel
    big small large tiny huge little tall short long wide narrow high low thin thick
    round square rectangular circular oval flat
    old new modern empty full open closed clean dirty
    other second first third last only single same another
    left right middle upper lower front back top bottom
    colored coloured striped patterned dark light pale bright""".split()
)
_DETERMINERS = frozenset("the a an this that these those some".split())
#: Words that end a noun phrase ("the chair with a red cushion", "the table, near ...").
_CUT = frozenset(
    ", that which who whose where with from facing and having in at inside for near by".split()
)
_ANCHOR_LEADING = _DETERMINERS | {"to", "from", "of"}
_NOT_NAME = MODIFIERS | LINKING | LEADING
_COMPLEMENTS = re.compile(r"\s+(?:it|them|itself|themselves)$")


_LOOKUP: Callable[[str], str | None] | None = categories.lookup
_CATEGORIES = frozenset(categories.categories())


@lru_cache(maxsize=8192)
def known_class(phrase: str) -> bool:
    """True when the category table knows ``phrase`` (a label or a category, plural or not)."""
    if not phrase:
        return False
    if phrase in _CATEGORIES:
        return True
    return _LOOKUP is not None and _LOOKUP(phrase) is not None


@dataclass(frozen=True)
class ParsedQuery:
    """A referring query split into its parts."""

    target: str
    """Target class as written, lower case (e.g. "office chair", "kitchen cabinets")."""
    anchors: list[str] = field(default_factory=list)
    """Anchor class(es) as written; two for ``between``, none without a relation."""
    relation: str | None = None
    """Fine relation, one of ``RELATIONS``; None when the query names none."""
    phrase: str = ""
    """The relation words found (e.g. "close to", "with ... on top")."""
    conditions: list[str] = field(default_factory=list)
    """Words describing target or anchors (colour, size, ...), in reading order."""


def _words(text: str) -> list[str]:
    return text.split()


def _strip_leading(words: list[str], stop: frozenset[str]) -> list[str]:
    """Drop leading ``stop`` words, but not a known class that ends the phrase ("the can that is")."""
    i = 0
    while i < len(words) and words[i] in stop:
        ends = i + 1 == len(words) or words[i + 1] in _CUT or words[i + 1] in LINKING
        if ends and known_class(words[i]):
            break
        i += 1
    return words[i:]


def _strip_trailing(words: list[str], stop: frozenset[str]) -> list[str]:
    j = len(words)
    while j > 0 and words[j - 1] in stop:
        j -= 1
    return words[:j]


def _noun_phrase(text: str, *, leading: frozenset[str] = _DETERMINERS) -> tuple[str, list[str]]:
    """(class name, describing words) of a noun phrase; ("", []) when nothing names a class."""
    words = _strip_leading(_words(text), leading)
    cut = next((i for i, w in enumerate(words) if w in _CUT), len(words))
    words = _strip_leading(_strip_trailing(words[:cut], LINKING), _DETERMINERS)
    if not words:
        return "", []
    k = next((n for n in range(len(words), 0, -1) if known_class(" ".join(words[-n:]))), 0)
    start = len(words) - max(k, 1)
    # Content words before the known class belong to the name ("end table", "recycling bin").
    while start > 0 and words[start - 1] not in _NOT_NAME:
        start -= 1
    name = words[start:]
    while len(name) > 1 and name[0] in MODIFIERS and not known_class(" ".join(name)):
        name = name[1:]
    return " ".join(name), [w for w in words[: len(words) - len(name)] if w not in _NOT_NAME - MODIFIERS]


def _matches(text: str) -> list[tuple[int, int, str, str]]:
    """Every (start, end, relation, phrase) match of a relation phrase, as whole words."""
    found = []
    for relation, phrases in PHRASES.items():
        for phrase in phrases:
            for m in re.finditer(rf"(?<![\w']){re.escape(phrase)}(?![\w'])", text):
                found.append((m.start(), m.end(), relation, phrase))
    return sorted(found, key=lambda m: (m[0], -(m[1] - m[0])))


def _normalise(utterance: str) -> str:
    text = utterance.lower().replace("’", "'")
    text = re.sub(r"'s\b", "", text)
    text = re.sub(r"[^a-z0-9,' ]+", " ", text).replace("'", " ")
    text = re.sub(r"\s*,\s*", " , ", text)
    return " ".join(text.split()).strip(" ,")


_WITH_ON_TOP = re.compile(
    r"^(?P<t>.+?)\s+(?:with|that\s+has|that\s+have|which\s+has|which\s+have|having)\s+(?P<a>.+?)\s+"
    r"(?P<p>on\s+top\s+of\s+(?:it|them)|on\s+(?:its|their)\s+top|on\s+top|on\s+(?:it|them)|"
    r"upon\s+(?:it|them)|on\s+the\s+top)$"
)
_OF_THE = re.compile(r"^(?:of|from|among)\s+(?P<cls>.+?)\s+,\s+(?P<rest>.+)$")


def _from_parts(
    target_text: str, anchor_texts: list[str], relation: str, phrase: str, leading: frozenset[str]
) -> ParsedQuery | None:
    target, cond = _noun_phrase(target_text, leading=leading)
    anchors = []
    for a in anchor_texts:
        a = _COMPLEMENTS.sub("", a.strip())
        later = [m[0] for m in _matches(a) if m[0] > 0]  # "the table near the window": the first phrase
        name, c = _noun_phrase(a[: min(later)] if later else a, leading=_ANCHOR_LEADING)
        anchors.append(name)
        cond = cond + c
    if not target or not anchors or not all(anchors):
        return None
    return ParsedQuery(target, anchors, relation, phrase, cond)


def _split_anchors(relation: str, rest: str) -> list[str] | None:
    if relation != "between":
        return [rest]
    parts = re.split(r"\s+and\s+", rest, maxsplit=1)
    return parts if len(parts) == 2 else None


def _parse(text: str) -> ParsedQuery | None:
    m = _WITH_ON_TOP.match(text)
    if m:
        return _from_parts(m["t"], [m["a"]], "supporting", "with ... on top", LEADING)
    for start, end, relation, phrase in _matches(text):
        left, right = text[:start].strip(" ,"), text[end:].strip(" ,")
        if not _noun_phrase(left, leading=LEADING)[0]:
            # "<relation> the <anchor>, <verb> the <target>"
            if not left and " , " in right:
                anchor_text, target_text = right.split(" , ", 1)
                anchors = _split_anchors(relation, anchor_text)
                if anchors:
                    got = _from_parts(target_text, anchors, relation, phrase, LEADING)
                    if got:
                        return got
            continue
        if not right and relation in INVERSE:
            # "the <target> that the <anchor> is <relation>": the relation seen from the anchor
            inv = re.match(r"^(?P<t>.+?)\s+(?:that|which|where)\s+(?P<a>.+)$", left)
            if inv:
                got = _from_parts(inv["t"], [inv["a"]], INVERSE[relation], phrase, LEADING)
                if got:
                    return got
            continue
        anchors = _split_anchors(relation, right)
        if anchors is None:
            continue
        got = _from_parts(left, anchors, relation, phrase, LEADING)
        if got:
            return got
    return None


def parse_query(utterance: str) -> ParsedQuery | None:
    """Target, anchors and relation of ``utterance``; None when it names no target class.

    A query that names a class but no relation it can read ("the red chair")
    gives that target with ``relation=None`` and no anchors.
    """
    text = _normalise(str(utterance))
    if not text:
        return None
    of = _OF_THE.match(text)
    if of and re.search(r"\bones?\b", of["rest"]):  # "of the chairs, pick the one closest to the desk"
        text = re.sub(r"\bones?\b", of["cls"], of["rest"], count=1)
    got = _parse(text)
    if got is not None:
        return got
    if any(True for _ in _matches(text)):
        return None  # a relation word, but no target/anchor split reads: not a plain class name
    target, cond = _noun_phrase(text, leading=LEADING)
    return ParsedQuery(target, [], None, "", cond) if target else None


@lru_cache(maxsize=4096)
def _category_key(name: str) -> str:
    """The name two classes are compared by: the category merge, else the plain words."""
    raw = _LOOKUP(name) if _LOOKUP is not None else None  # a label as 3RScan spells it
    if raw is not None:
        return raw
    words = _normalise(name).replace(",", " ").split()
    text = " ".join(words)
    if not text:
        return ""
    for k in range(len(words)):  # the name, then its head ("end table" -> "table")
        tail = " ".join(words[k:])
        cat = _LOOKUP(tail) if _LOOKUP is not None else None
        cat = cat or (tail if tail in _CATEGORIES else None)
        if cat is not None:
            return cat
    return basic_normalize(text)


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
    words = re.sub(r"[^a-z0-9]+", " ", str(name).lower()).split()
    if not words:
        return ""
    words[-1] = _singular(words[-1])
    return " ".join(words)


def normalize_category(name: str) -> str:
    """The category ``name`` denotes: the benchmark's merge ("couch" -> "sofa", "end table" ->
    "table" through its head noun), else its normalised words ("Wooden Gizmos" -> "wooden gizmo")."""
    return _category_key(str(name))


def same_category(a: str, b: str) -> bool:
    """True when two class names denote the same category (see ``normalize_category``)."""
    na, nb = normalize_category(a), normalize_category(b)
    return bool(na) and na == nb
