"""Utterance templates of the descriptions, with varied relation words.

Every template reads "<target part> <relation phrase> <anchor part>" so that a
parser finding the longest ``RELATION_PHRASES`` phrase recovers target,
relation and anchors (``cgb.perception.oracle.text.parse_query`` does): the
target part is "the X", "find the X that is", "the X which is" or "locate the
X"; the anchor part is "the Y" or, for between, "the Y and the Z". Category
names never contain relation words (a test checks the mapping).
"""

from __future__ import annotations

import random

from cgb.benchmark.record import RELATION_PHRASES, RELATIONS

#: Templates for one anchor; {t} target, {p} relation phrase, {a} anchor.
SINGLE_TEMPLATES = (
    "the {t} {p} the {a}",
    "find the {t} that is {p} the {a}",
    "the {t} which is {p} the {a}",
    "locate the {t} {p} the {a}",
)

#: Templates for between; {a} and {b} are the two anchors.
BETWEEN_TEMPLATES = (
    "the {t} between the {a} and the {b}",
    "find the {t} that is between the {a} and the {b}",
    "the {t} which is between the {a} and the {b}",
    "locate the {t} between the {a} and the {b}",
)


def render(template: str, relation: str, phrase: str, target: str, anchors: list[str]) -> str:
    """Fill one template."""
    if relation == "between":
        if len(anchors) != 2:
            raise ValueError(f"between needs two anchors, got {anchors!r}")
        return template.format(t=target, a=anchors[0], b=anchors[1])
    if len(anchors) != 1:
        raise ValueError(f"{relation} needs one anchor, got {anchors!r}")
    return template.format(t=target, p=phrase, a=anchors[0])


def all_forms(relation: str, target: str, anchors: list[str]) -> list[str]:
    """Every utterance the templates can produce for these words."""
    if relation not in RELATIONS:
        raise ValueError(f"unknown relation {relation!r}")
    if relation == "between":
        return [render(t, relation, "between", target, anchors) for t in BETWEEN_TEMPLATES]
    return [render(t, relation, p, target, anchors)
            for t in SINGLE_TEMPLATES for p in RELATION_PHRASES[relation]]


def make_utterance(relation: str, target: str, anchors: list[str], *, seed: int = 0, key: str = "") -> str:
    """One utterance, its template and phrase drawn from (seed, key) only.

    Seeding with the description's own key keeps every utterance independent
    of the order in which descriptions are generated.
    """
    rng = random.Random(f"{seed}|{key}|{relation}|{target}|{'|'.join(anchors)}")
    return rng.choice(all_forms(relation, target, anchors))
