"""Utterances in ReferIt3D's Sr3D phrasing, and their tokens.

Sr3D (referit3d/referit3d, ``data/language/sr3d/references_to_human_language.json``)
writes a reference as a sentence of one template set per coarse type, a verb
in front ("the", "find the", "choose the", "select the"; "pick the" in its
allocentric set) and one of the relation's words:

- every relation: "<verb> <target> that <is> <words> the <anchor>";
- supporting also: "<verb> <target> with a <anchor> on top of it",
  "... on its top", "... on top";
- closest, when the target is right next to the anchor (``next_to``): the
  words "next to" / "beside" instead of the proximity words;
- between: "<verb> <target> that <is> between the <a> and the <b>", or, when
  the target sits in the middle of the anchors (``in_center``), "in the
  middle of" / "in the center of" instead of "between".

``RELATION_WORDS`` holds Sr3D's words per relation plus the variants the paper
uses ("closest to", "nearest to", "placed on"). Plural category names take
"are", "them" and "their". Style ``sr3d`` (the default) writes all of them;
``compat`` is the subset with the verbs "the" / "find the" and the relative
clause only (no "with ... on top" forms), for query readers that know only
those forms.
"""

from __future__ import annotations

import random
import re

#: Verbs in front of the target (Sr3D's, "pick" from its allocentric set).
VERBS = ("the", "find the", "choose the", "select the", "pick the")

#: Relation words per fine relation: Sr3D's, then the paper's extra variants.
RELATION_WORDS: dict[str, tuple[str, ...]] = {
    "supported_by": ("on top of", "on", "lying on", "placed on"),
    "supporting": ("supporting",),
    "above": ("above", "over"),
    "below": ("below", "under", "beneath", "underneath"),
    "closest": ("closer to", "close to", "near", "closest to", "nearest to"),
    "farthest": ("farthest from", "far from", "far away from"),
    "between": ("between",),
}
#: Closest, when the target is right next to the anchor (Sr3D's NEXT_TO condition).
NEXT_TO_WORDS = ("next to", "beside")
#: Between, when the target lies in the middle of the anchors (Sr3D's IN_CENTER condition).
CENTER_WORDS = ("in the middle of", "in the center of")

#: Every phrase written for a relation, whatever the condition (for vocabularies).
ALL_WORDS: dict[str, tuple[str, ...]] = {
    **RELATION_WORDS,
    "closest": RELATION_WORDS["closest"] + NEXT_TO_WORDS,
    "between": RELATION_WORDS["between"] + CENTER_WORDS,
}

#: Category names that are plural nouns (the paper's 225 categories).
PLURAL_CATEGORIES = frozenset({"blinds", "sheets", "dumbbells", "shades", "weights", "mandarins"})

STYLES = ("sr3d", "compat")
_COMPAT_VERBS = ("the", "find the")


def _is_plural(name: str) -> bool:
    return name in PLURAL_CATEGORIES


def _article(name: str) -> str:
    if _is_plural(name):
        return ""
    return "an " if name[:1] in "aeiou" else "a "


def _clause(verb: str, target: str, words: str, anchors: str) -> str:
    be = "are" if _is_plural(target) else "is"
    return f"{verb} {target} that {be} {words} {anchors}"


def _with_on_top(verb: str, target: str, anchor: str) -> list[str]:
    pron, poss = ("them", "their") if _is_plural(target) else ("it", "its")
    head = f"{verb} {target} with {_article(anchor)}{anchor}"
    return [f"{head} on top of {pron}", f"{head} on {poss} top", f"{head} on top"]


def form_sets(relation: str, target: str, anchors: list[str], *, next_to: bool = False,
              in_center: bool = False, style: str = "sr3d") -> list[list[str]]:
    """The utterances of each template set that fits (Sr3D draws a set, then a sentence).

    ``next_to`` applies to closest, ``in_center`` to between (see the module
    docstring); ``style`` is ``sr3d`` (all forms) or ``compat``.
    """
    if relation not in RELATION_WORDS:
        raise ValueError(f"unknown relation {relation!r}")
    if style not in STYLES:
        raise ValueError(f"utterance style must be one of {STYLES}, not {style!r}")
    need = 2 if relation == "between" else 1
    if len(anchors) != need:
        raise ValueError(f"{relation} needs {need} anchor(s), got {anchors!r}")
    verbs = VERBS if style == "sr3d" else _COMPAT_VERBS
    if relation == "between":
        words = CENTER_WORDS if in_center else RELATION_WORDS["between"]
        tail = f"the {anchors[0]} and the {anchors[1]}"
    else:
        words = NEXT_TO_WORDS if relation == "closest" and next_to else RELATION_WORDS[relation]
        tail = f"the {anchors[0]}"
    sets = [[_clause(v, target, w, tail) for v in verbs for w in words]]
    if relation == "supporting" and style == "sr3d":
        sets.append([u for v in verbs for u in _with_on_top(v, target, anchors[0])])
    return sets


def all_forms(relation: str, target: str, anchors: list[str], **kw: object) -> list[str]:
    """Every utterance the templates give for these words and conditions (``form_sets`` keywords)."""
    return [u for group in form_sets(relation, target, anchors, **kw) for u in group]  # type: ignore[arg-type]


def make_utterance(relation: str, target: str, anchors: list[str], *, seed: int = 0, key: str = "",
                   next_to: bool = False, in_center: bool = False, style: str = "sr3d") -> str:
    """One utterance: a template set, then a form of it, drawn from (seed, key) only.

    Seeding with the description's own key keeps every utterance independent
    of the order in which descriptions are generated.
    """
    rng = random.Random(f"{seed}|{key}|{relation}|{target}|{'|'.join(anchors)}")
    sets = form_sets(relation, target, anchors, next_to=next_to, in_center=in_center, style=style)
    return rng.choice(rng.choice(sets))


_PUNCT = re.compile(r"[.?!,:;/\\\-~*_=]")


def tokens(utterance: str) -> list[str]:
    """Sr3D-style tokens: lower case, punctuation to spaces, split on whitespace."""
    return _PUNCT.sub(" ", utterance.lower()).split()
