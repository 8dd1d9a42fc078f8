"""Parsers: tables of well-formed and malformed model outputs per answer type."""

from __future__ import annotations

import pytest

from cgb.perception import questions as q
from cgb.perception.lenient_json import JSONRecoveryError, parse_json_object
from cgb.perception.parsing import parse_answer, to_id
from tests.perception.question_samples import IDS, KINDS, example

INVALID = None  # expected = INVALID: valid is False and error is feedback

# (kind, model output, expected fields or INVALID)
CASES: list[tuple[str, str, dict | None]] = [
    # --- query analysis
    ("query_analysis", '{"target_class": "chair", "anchor_classes": ["table"], "relation": "closest to", "conditions": []}',
     {"target_class": "chair", "anchor_classes": ["table"], "relation": "closest to", "conditions": []}),
    ("query_analysis", "```json\n{'target_class': 'lamp', 'anchor_class': 'desk', 'relation': 'on',}\n```",
     {"target_class": "lamp", "anchor_classes": ["desk"], "relation": "on", "conditions": []}),
    ("query_analysis", 'Here you go:\n{"target_class": "cup", "anchor_classes": ["sink", "oven"], "conditions": "red"} Thanks!',
     {"target_class": "cup", "anchor_classes": ["sink", "oven"], "conditions": ["red"]}),
    ("query_analysis", '{"target_class": "pillow", "anchor_classes": ["bed"], "relation": "on", "conditions": ["whi',
     {"target_class": "pillow", "anchor_classes": ["bed"], "relation": "on", "conditions": []}),
    ("query_analysis", '{"anchor_classes": ["bed"]}', INVALID),
    ("query_analysis", '{"target_class": "", "anchor_classes": ["bed"]}', INVALID),
    ("query_analysis", "", INVALID),
    ("query_analysis", "I cannot help with that.", INVALID),
    # --- classification
    ("query_classification", '{"reasoning": "support", "verifiable": true}', {"verifiable": True}),
    ("query_classification", "{'verifiable': False}", {"verifiable": False}),
    ("query_classification", '{"verifiable": "yes"}', {"verifiable": True}),
    ("query_classification", '{"query_type": "unverifiable"}', {"verifiable": False}),
    ("query_classification", '{"verifiable": "maybe"}', INVALID),
    ("query_classification", '{"reasoning": "closest', INVALID),
    # --- memory retrieval, unverifiable
    ("memory_retrieval_unverifiable", '{"selected_image_ids": ["00003", "00012", "00045"], "unique_question": 7}',
     {"anchor_image_ids": [3, 12, 45], "target_class_image_id": 7}),
    ("memory_retrieval_unverifiable", '{"selected_image_ids": ["image 3", "12.color"], "unique_question": -1}',
     {"anchor_image_ids": [3, 12], "target_class_image_id": None}),
    ("memory_retrieval_unverifiable", '{"selected_image_ids": [3, 7, 12, 45, 3]}',
     {"anchor_image_ids": [3, 7, 12], "target_class_image_id": None}),
    ("memory_retrieval_unverifiable", '{"selected_image_ids": "3, 45", "unique_question": "none"}',
     {"anchor_image_ids": [3, 45], "target_class_image_id": None}),
    ("memory_retrieval_unverifiable", '{"reasoning": "ok", "selected_image_ids": [3, 7], "unique_question": 1',
     {"anchor_image_ids": [3, 7], "target_class_image_id": None}),
    ("memory_retrieval_unverifiable", '{"selected_image_ids": [3, 99], "unique_question": 7}', INVALID),
    ("memory_retrieval_unverifiable", '{"selected_image_ids": [3], "unique_question": 8}', INVALID),
    ("memory_retrieval_unverifiable", '{"unique_question": 7}', INVALID),
    # --- memory retrieval, verifiable
    ("memory_retrieval_verifiable",
     '{"find_or_not": true, "target_image_id": 12, "anchor_image_id": 45, "extended_description": "red lamp", "unique_question": 12}',
     {"found": True, "target_image_id": 12, "anchor_image_id": 45, "description": "red lamp", "target_class_image_id": 12}),
    ("memory_retrieval_verifiable", '{"find_or_not": False, "target_image_id": -1, "anchor_image_id": 7, "unique_question": 3}',
     {"found": False, "target_image_id": None, "anchor_image_id": 7, "target_class_image_id": 3}),
    ("memory_retrieval_verifiable", '{"find_or_not": true, "target_image_id": null}',
     {"found": False, "target_image_id": None}),
    ("memory_retrieval_verifiable", '{"target_image_id": "00045"}', {"found": True, "target_image_id": 45}),
    ("memory_retrieval_verifiable", '{"find_or_not": true, "target_image_id": 5}', INVALID),
    ("memory_retrieval_verifiable", '{"reasoning": "nothing here"}', INVALID),
    # --- OSS (seek target)
    ("oss_selection", '{"target_image_id": 7, "reference_image_ids": [3], "extended_description": "a chair",'
                      ' "extended_description_withposition": "a chair on the left"}',
     {"image_id": 7, "found": True, "description": "a chair on the left"}),
    ("oss_selection", '{"target_image_id": -1}', {"image_id": None, "found": False}),
    ("oss_selection", '{"target_image_id": "Image 45", "extended_description": "grey"}',
     {"image_id": 45, "found": True, "description": "grey"}),
    ("oss_selection", '{"target_image_id": 2.0}', INVALID),
    ("oss_selection", '{"target_image_id": 7.5}', INVALID),
    ("oss_selection", '{"target_image_id": true}', INVALID),
    # --- relation parsing
    ("relation_parsing", '{"reasoning": "up"}', {"direction": "up"}),
    ("relation_parsing", '{"reasoning": "Between"}', {"direction": "between"}),
    ("relation_parsing", "{'relation': 'far'}", {"direction": "far"}),
    ("relation_parsing", '{"reasoning": "down: the anchor is on top of the target"}', {"direction": "down"}),
    ("relation_parsing", '{"reasoning": "the target is under the anchor"}', {"direction": "down"}),
    ("relation_parsing", '```\n{"reasoning": "near",}\n```', {"direction": "near"}),
    ("relation_parsing", '{"reasoning": "sideways"}', INVALID),
    ("relation_parsing", "near", INVALID),
    # --- SRAS target choice
    ("sras_target_choice", '{"target_image_id": 3, "reference_image_ids": [7, 12]}', {"image_id": 3, "found": True}),
    ("sras_target_choice", '{"target_image_id": "00012", "extended_description_withposition": "top', {"image_id": 12}),
    ("sras_target_choice", '{"target_image_id": 100}', INVALID),
    # --- compare
    ("compare", '{"reasoning": "same spot", "images_same_or_not": true}', {"same_position": True}),
    ("compare", '{"images_same_or_not": "false"}', {"same_position": False}),
    ("compare", "{'images_same_or_not': False,}", {"same_position": False}),
    ("compare", '{"reasoning": "moved"}', INVALID),
    ("compare", '{"answer": {"images_same_or_not": true}}', {"same_position": True}),
    ("compare", '{"answer": {"reasoning": "x"}}', INVALID),
    # --- fallback
    ("fallback", '{"match_query_id": 12, "object_image_id": -1}', {"image_id": 12, "match": "query"}),
    ("fallback", '{"match_query_id": -1, "object_image_id": "00007"}', {"image_id": 7, "match": "class"}),
    ("fallback", '{"match_query_id": -1, "object_image_id": -1}', {"image_id": None, "match": "none"}),
    ("fallback", '{"match_query_id": null, "object_image_id": None}', {"image_id": None, "match": "none"}),
    ("fallback", '{"match_query_id": 13}', INVALID),
    ("fallback", '{"extended_description": "x"}', INVALID),
    # --- good views
    ("good_views", '{"reasoning_process": "ok", "image_ids": [12, 3, 45]}', {"image_ids": [12, 3, 45]}),
    ("good_views", '{"image_ids": [3, 7, 12, 45, 7]}', {"image_ids": [3, 7, 12, 45]}),
    ("good_views", '{"image_ids": ["3", "image 7"]}', {"image_ids": [3, 7]}),
    ("good_views", '{"image_ids": []}', {"image_ids": []}),
    ("good_views", '{"image_ids": [3, 4]}', INVALID),
    # --- box choice (3 detections: ids 0..2)
    ("box_choice", '{"reasoning": "left one", "object_id": 0}', {"box_index": 0}),
    ("box_choice", '{"object_id": "2"}', {"box_index": 2}),
    ("box_choice", '{"object_id": -1}', {"box_index": None}),
    ("box_choice", '{"object_id": 3}', INVALID),
    ("box_choice", '{"object_id": "the chair"}', INVALID),
    # --- size limit
    ("size_limit", '{"reasoning": "small, complete", "limit": false}', {"large": False, "cut_off": False}),
    ("size_limit", '{"limit": true}', {"large": False, "cut_off": True}),
    ("size_limit", '{"large": true, "cut_off": false, "limit": true}', {"large": True, "cut_off": False}),
    ("size_limit", '{"reasoning": "sofa"}', INVALID),
    # --- image selection (VLM-Grounder)
    ("image_selection", '{"target_image_id": 45, "reference_image_ids": [3]}', {"image_id": 45, "found": True}),
    ("image_selection", '{"target_image_id": -1}', {"image_id": None, "found": False}),
    ("image_selection", '{"target_image_id": 46}', INVALID),
    # --- category judge (candidates couch, table, sofa chair)
    ("category_judge", '{"matching": ["couch"]}', {"matching": ["couch"]}),
    ("category_judge", '{"matching": ["Couch", "sofa chair", "couch"]}', {"matching": ["couch", "sofa chair"]}),
    ("category_judge", '{"matching": []}', {"matching": []}),
    ("category_judge", '{"matching": "couch"}', {"matching": ["couch"]}),
    ("category_judge", '{"matching": ["bed"]}', INVALID),
]


@pytest.mark.parametrize(("kind", "text", "expected"), CASES)
def test_parse_table(kind: str, text: str, expected: dict | None) -> None:
    question = example(kind)
    answer = parse_answer(question, text)
    assert isinstance(answer, type(question).answer_type)
    assert answer.raw == text
    if expected is INVALID:
        assert not answer.valid
        assert answer.error and "could not be used" in answer.error
        return
    assert answer.valid, answer.error
    for name, value in expected.items():
        assert getattr(answer, name) == value, name


def test_every_kind_has_cases() -> None:
    kinds = {c[0] for c in CASES}
    assert kinds == set(KINDS)
    assert all(any(c[0] == k and c[2] is INVALID for c in CASES) for k in KINDS)


def test_feedback_names_valid_ids() -> None:
    answer = parse_answer(example("sras_target_choice"), '{"target_image_id": 99}')
    assert "99" in answer.error
    for i in IDS:
        assert str(i) in answer.error
    box = parse_answer(example("box_choice"), '{"object_id": 9}')
    assert "0 to 2" in box.error


def test_oss_anchor_seek_reads_anchor_field() -> None:
    question = example("oss_selection")
    question.seek = "anchor"
    answer = parse_answer(question, '{"anchor_image_id": 12, "target_image_id": 3}')
    assert answer.valid and answer.image_id == 12
    assert not parse_answer(question, '{"target_image_id": 3}').valid


@pytest.mark.parametrize(
    ("value", "expected"),
    [(12, 12), ("00045", 45), ("image 12", 12), ("12.color", 12), ("ID: 7", 7), (-1, None), ("-1", None),
     (None, None), ("none", None), ("", None), (3.0, 3), ([5], 5)],
)
def test_to_id(value, expected) -> None:
    assert to_id(value, "x") == expected


@pytest.mark.parametrize(
    ("text", "expected", "truncated"),
    [
        ('{"a": 1}', {"a": 1}, False),
        ('```json\n{"a": 1, "b": [1, 2,],}\n```', {"a": 1, "b": [1, 2]}, False),
        ("Sure! {'a': True, 'b': None} hope this helps", {"a": True, "b": None}, False),
        ('{"a": 1, "b": "cut sh', {"a": 1}, True),
        ('{"a": [3, 5', {"a": [3]}, True),
        ('{"a": {"b": 1, "c": "x', {"a": {"b": 1}}, True),
        ('{a: 00045, b: image 12}', {"a": 45, "b": "image 12"}, False),
        ('{"reasoning": "x", // a comment copied from the prompt\n "id": 4}', {"reasoning": "x", "id": 4}, False),
        ("{'x': 'say \"hi\"'}", {"x": 'say "hi"'}, False),
        ('I think {maybe} so: {"a": 2}', {"a": 2}, False),
        ('[{"a": 1}]', {"a": 1}, False),
        ('{"a": "line\nbreak"}', {"a": "line\nbreak"}, False),
        ("```json\n{\"a\": 7, \"b\": 1}", {"a": 7, "b": 1}, False),
        ("```json\n{\"a\": 7, \"b\": 1", {"a": 7}, True),
    ],
)
def test_lenient_json(text: str, expected: dict, truncated: bool) -> None:
    data, was_truncated = parse_json_object(text)
    assert data == expected
    assert was_truncated == truncated


@pytest.mark.parametrize("text", ["", "   ", "no json at all", '{"a": 7', "```json\n```"])
def test_lenient_json_gives_up(text: str) -> None:
    with pytest.raises(JSONRecoveryError):
        parse_json_object(text)


def test_parse_answer_rejects_unknown_kind() -> None:
    with pytest.raises(TypeError):
        parse_answer(q.Question(), "{}")
