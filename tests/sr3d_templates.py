"""ReferIt3D's Sr3D utterance templates, transcribed once for every test that checks against them.

Source: ReferIt3D's Sr3D generator, referit3d/referit3d,
``referit3d/data/language/sr3d/references_to_human_language.json``: its
``templates`` (sets of sentence frames per coarse type, each with the
conditions under which Sr3D draws it) and its ``relations`` (the words of
each fine relation, ``a/b/c``). Verbatim and in the file's order, the double
space in one ``support`` sentence included. Left out, as the benchmark does
not use them: the ``allocentric`` set and the front/back/left/right words.

Users: ``tests/benchmark/test_utterances.py`` (the description generator) and
``tests/perception/test_query_parser.py`` (the query parser).
"""

from __future__ import annotations

# Coarse type -> [(conditions, sentences)], one entry per template set of the file.
SR3D_TEMPLATES: dict[str, list[tuple[list[str], list[str]]]] = {
    "support": [
        ([], ["the %target% that %target_verb% %relation% the %anchor%",
              "find the %target% that %target_verb% %relation% the %anchor%",
              "choose the %target% that %target_verb% %relation% the %anchor%",
              "select the %target% that %target_verb%  %relation% the %anchor%"]),
        (["SUPPORTING_RELATION"], [
            "the %target% with %anchor_article% %anchor% on top of %target_object_pronoun%",
            "find the %target% with %anchor_article% %anchor% on top of %target_object_pronoun%",
            "choose the %target% with %anchor_article% %anchor% on top of %target_object_pronoun%",
            "select the %target% with %anchor_article% %anchor% on top of %target_object_pronoun%",
            "the %target% with %anchor_article% %anchor% on %target_possessive_pronoun% top",
            "find the %target% with %anchor_article% %anchor% on %target_possessive_pronoun% top",
            "select the %target% with %anchor_article% %anchor% on %target_possessive_pronoun% top",
            "choose the %target% with %anchor_article% %anchor% on %target_possessive_pronoun% top",
            "the %target% with %anchor_article% %anchor% on top",
            "find the %target% with %anchor_article% %anchor% on top",
            "select the %target% with %anchor_article% %anchor% on top",
            "choose the %target% with %anchor_article% %anchor% on top"]),
    ],
    "vertical": [
        ([], ["the %target% that %target_verb% %relation% the %anchor%",
              "find the %target% that %target_verb% %relation% the %anchor%",
              "choose the %target% that %target_verb% %relation% the %anchor%",
              "select the %target% that %target_verb% %relation% the %anchor%"]),
    ],
    "horizontal": [
        (["NOT_NEXT_TO"], ["the %target% that %target_verb% %relation% the %anchor%",
                           "find the %target% that %target_verb% %relation% the %anchor%",
                           "choose the %target% that %target_verb% %relation% the %anchor%",
                           "select the %target% that %target_verb% %relation% the %anchor%"]),
        (["NEXT_TO"], ["the %target% that %target_verb% next to the %anchor%",
                       "find the %target% that %target_verb% next to the %anchor%",
                       "choose the %target% that %target_verb% next to the %anchor%",
                       "the %target% that %target_verb% beside the %anchor%",
                       "choose the %target% that %target_verb% beside the %anchor%",
                       "find the %target% that %target_verb% beside the %anchor%"]),
    ],
    "between": [
        (["NOT_IN_CENTER"], ["the %target% that %target_verb% between the %anchor% and the %anchor_2%",
                             "choose the %target% that %target_verb% between the %anchor% and the %anchor_2%",
                             "find the %target% that %target_verb% between the %anchor% and the %anchor_2%"]),
        (["IN_CENTER"], [
            "the %target% that %target_verb% in the middle of the %anchor% and the %anchor_2%",
            "choose the %target% that %target_verb% in the middle of the %anchor% and the %anchor_2%",
            "find the %target% that %target_verb% in the middle of the %anchor% and the %anchor_2%"]),
        (["IN_CENTER"], [
            "the %target% that %target_verb% in the center of the %anchor% and the %anchor_2%",
            "choose the %target% that %target_verb% in the center of the %anchor% and the %anchor_2%",
            "select the %target% that %target_verb% in the center of the %anchor% and the %anchor_2%"]),
    ],
}

# Sr3D's fine relation (its spelling, ``supported-by``) -> its words, ``a/b/c``, in the file's order.
SR3D_RELATIONS: dict[str, str] = {
    "supported-by": "on top of/on/lying on", "supporting": "supporting", "above": "above/over",
    "below": "below/under/beneath/underneath", "farthest": "farthest from/far from/far away from",
    "closest": "closer to/close to/near",
}

# Which template set each fine relation's sentences come from (Sr3D's coarse reference types).
SR3D_COARSE: dict[str, str] = {
    "supported-by": "support", "supporting": "support", "above": "vertical", "below": "vertical",
    "farthest": "horizontal", "closest": "horizontal", "between": "between",
}


def sr3d_sentences(coarse: str, conditions: list[str] | None = None) -> list[str]:
    """The frames of ``coarse``'s template sets with exactly ``conditions`` (None: every set), in file order."""
    return [s for conds, sentences in SR3D_TEMPLATES[coarse] if conditions is None or conds == conditions
            for s in sentences]
