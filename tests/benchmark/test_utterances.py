"""The description generator's utterances against ReferIt3D's own Sr3D templates.

``SR3D_TEMPLATES`` and ``SR3D_RELATIONS`` (``tests/sr3d_templates.py``) are
transcribed from referit3d/referit3d,
``referit3d/data/language/sr3d/references_to_human_language.json`` (template
sets per coarse type with their conditions, and the relation words). The
generator must produce every sentence of every set that applies, and nothing
that is not such a sentence up to the extensions the paper asks for
(``EXTRA``): the verb "pick" and the verbs of the other sets in every set,
and the words "closest to", "nearest to", "placed on".
"""

from __future__ import annotations

import itertools
import re

import pytest
from tests.sr3d_templates import SR3D_COARSE, SR3D_RELATIONS, SR3D_TEMPLATES

from cgb.benchmark.record import RELATION_PHRASES, RELATIONS
from cgb.benchmark.utterances import ALL_WORDS, all_forms, make_utterance, tokens
from cgb.scenes.categories import categories

# --- Sr3D's templates: SR3D_TEMPLATES, SR3D_RELATIONS (tests/sr3d_templates.py) --------------
SR3D_VERBS = ("the", "find the", "choose the", "select the")
# --- the paper's extensions ----------------------------------------------------------------
EXTRA = {"verbs": ("pick the",), "words": {"closest": ("closest to", "nearest to"),
                                           "supported-by": ("placed on",)}}


def _sr3d_name(relation: str) -> str:
    return relation.replace("_", "-")


def _holds(conds: list[str], relation: str, next_to: bool, in_center: bool) -> bool:
    ok = {"NEXT_TO": relation == "closest" and next_to, "NOT_NEXT_TO": not (relation == "closest" and next_to),
          "IN_CENTER": in_center, "NOT_IN_CENTER": not in_center,
          "SUPPORTING_RELATION": relation == "supporting"}
    return all(ok[c] for c in conds)


def _fill(sentence: str, target: str, anchors: list[str], word: str) -> str:
    plural = target == "blinds"
    art = "" if anchors[0] == "blinds" else ("an " if anchors[0][0] in "aeiou" else "a ")
    s = (sentence.replace("%target_verb%", "are" if plural else "is")
         .replace("%target_object_pronoun%", "them" if plural else "it")
         .replace("%target_possessive_pronoun%", "their" if plural else "its")
         .replace("%anchor_article% ", art).replace("%anchor_2%", anchors[-1])
         .replace("%target%", target).replace("%anchor%", anchors[0]).replace("%relation%", word))
    return " ".join(s.split())


def sr3d_forms(relation: str, target: str, anchors: list[str], *, next_to=False, in_center=False,
               extended=False) -> set[str]:
    """Sr3D's sentences for a reference; with ``extended`` the paper's extensions applied."""
    name = _sr3d_name(relation)
    words = SR3D_RELATIONS.get(name, "").split("/")
    if extended:
        words += list(EXTRA["words"].get(name, ()))
    out = set()
    for conds, sentences in SR3D_TEMPLATES[SR3D_COARSE[name]]:
        if not _holds(conds, relation, next_to, in_center):
            continue
        for sent in sentences:
            variants = [sent]
            if extended:  # any verb in front of any sentence of the set
                body = re.sub(r"^(the|find the|choose the|select the) ", "", sent)
                variants = [f"{v} {body}" for v in (*SR3D_VERBS, *EXTRA["verbs"])]
            for v in variants:
                for w in (words if "%relation%" in v else [""]):
                    out.add(_fill(v, target, anchors, w))
    return out


CASES = [
    ("closest", "office chair", ["tv stand"]), ("farthest", "chair", ["door"]),
    ("above", "lamp", ["table"]), ("below", "shoe", ["bed"]), ("supported_by", "cup", ["armchair"]),
    ("supporting", "table", ["laptop"]), ("supporting", "blinds", ["object"]),
    ("between", "blinds", ["sofa", "window"]), ("closest", "blinds", ["ottoman"]),
]


@pytest.mark.parametrize("relation, target, anchors", CASES)
@pytest.mark.parametrize("next_to, in_center", [(False, False), (True, False), (False, True)])
def test_forms_are_sr3d_templates(relation, target, anchors, next_to, in_center):
    ours = set(all_forms(relation, target, anchors, next_to=next_to, in_center=in_center))
    assert sr3d_forms(relation, target, anchors, next_to=next_to, in_center=in_center) <= ours
    assert ours == sr3d_forms(relation, target, anchors, next_to=next_to, in_center=in_center, extended=True)


def test_forms_read_like_the_issue_examples():
    assert "select the table that is close to the door" in all_forms("closest", "table", ["door"])
    assert "choose the window that is far away from the shoe" in all_forms("farthest", "window", ["shoe"])
    assert "the door that is in the middle of the curtain and the sink" in all_forms(
        "between", "door", ["curtain", "sink"], in_center=True)
    assert "find the desk with a laptop on top of it" in all_forms("supporting", "desk", ["laptop"])
    assert "the bed that is underneath the shelf" in all_forms("below", "bed", ["shelf"])
    assert "the table with an armchair on its top" in all_forms("supporting", "table", ["armchair"])


def test_compat_style_is_the_the_and_find_clauses():
    for relation, target, anchors in CASES:
        compat = set(all_forms(relation, target, anchors, style="compat"))
        full = set(all_forms(relation, target, anchors))
        assert compat and compat <= full
        assert all(re.match(r"^(the|find the) \S.* that (is|are) ", u) for u in compat), compat
        assert not any(" with " in u for u in compat)
    with pytest.raises(ValueError, match="style"):
        all_forms("closest", "chair", ["door"], style="fancy")


def test_every_relation_word_is_used_and_known():
    for relation in RELATIONS:
        anchors = ["sofa", "tv"] if relation == "between" else ["sofa"]
        used = " ".join(u for nt, ic in itertools.product((False, True), repeat=2)
                        for u in all_forms(relation, "chair", anchors, next_to=nt, in_center=ic))
        for phrase in ALL_WORDS[relation]:
            assert f" {phrase} " in used, (relation, phrase)
        assert set(ALL_WORDS[relation]) <= set(RELATION_PHRASES[relation])


def test_no_category_contains_a_relation_word():
    phrases = {p for ps in RELATION_PHRASES.values() for p in ps} | {"with", "that", "top"}
    for name in categories():
        for p in phrases:
            assert not re.search(rf"\b{re.escape(p)}\b", name), (name, p)


def test_choice_is_deterministic_and_spreads_over_sets():
    a = [make_utterance("supporting", "table", ["cup"], seed=1, key=str(i)) for i in range(200)]
    assert a == [make_utterance("supporting", "table", ["cup"], seed=1, key=str(i)) for i in range(200)]
    with_forms = sum(" with " in u for u in a)
    assert 60 < with_forms < 140  # one of two template sets, as Sr3D draws them
    assert len(set(a)) > 15


@pytest.mark.parametrize("text, toks", [
    ("the chair that is close to the door", ["the", "chair", "that", "is", "close", "to", "the", "door"]),
    ("Find the TV-stand, near the bed.", ["find", "the", "tv", "stand", "near", "the", "bed"]),
])
def test_tokens_follow_sr3d(text, toks):
    assert tokens(text) == toks
