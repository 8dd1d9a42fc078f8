"""Prompts: every question kind renders text asking for its parser's fields, with the right images."""

from __future__ import annotations

from dataclasses import replace

import pytest
from PIL import Image

from cgb.perception.prompts import SYSTEM, PromptConfig, render_prompt
from tests.perception.question_samples import IDS, KINDS, example

# JSON fields each prompt must name (the paper's names where it gives them).
FIELDS = {
    "query_analysis": ["target_class", "anchor_classes", "relation", "conditions"],
    "query_classification": ["verifiable"],
    "memory_retrieval_unverifiable": ["selected_image_ids", "unique_question"],
    "memory_retrieval_verifiable": ["find_or_not", "target_image_id", "anchor_image_id", "extended_description",
                                    "unique_question"],
    "oss_selection": ["target_image_id", "reference_image_ids", "extended_description_withposition"],
    "relation_parsing": ["reasoning", "up", "down", "near", "far", "between"],
    "sras_target_choice": ["target_image_id", "reference_image_ids", "extended_description"],
    "compare": ["images_same_or_not"],
    "fallback": ["match_query_id", "object_image_id", "extended_description"],
    "good_views": ["reasoning_process", "image_ids"],
    "box_choice": ["object_id"],
    "size_limit": ["limit", "large", "cut_off"],
    "image_selection": ["target_image_id", "reference_image_ids"],
    "category_judge": ["matching", "couch", "sofa chair"],
}
# Number of attached images for the examples (4 views -> one 4x1 grid).
N_IMAGES = {
    "query_analysis": 0, "query_classification": 0, "relation_parsing": 0, "category_judge": 0,
    "compare": 2, "box_choice": 1, "size_limit": 1, "good_views": 2,
}


@pytest.mark.parametrize("kind", KINDS)
def test_prompt_per_kind(kind: str) -> None:
    question = example(kind)
    spec = render_prompt(question)
    assert spec.system == SYSTEM and "JSON" in spec.system
    for name in FIELDS[kind]:
        assert name in spec.text, name
    assert "JSON" in spec.text
    assert len(spec.images) == N_IMAGES.get(kind, 1)
    assert all(isinstance(im, Image.Image) and im.mode == "RGB" for im in spec.images)
    if hasattr(question, "image_ids"):
        assert all(str(i) in spec.text for i in IDS)
    if hasattr(question, "query"):
        assert question.query in spec.text


@pytest.mark.parametrize("kind", KINDS)
def test_feedback_appended(kind: str) -> None:
    question = example(kind)
    plain = render_prompt(question).text
    again = render_prompt(replace(question, feedback="Use only ids 3, 7, 12, 45.")).text
    assert again.startswith(plain) and again.endswith("Use only ids 3, 7, 12, 45.")


def test_oss_anchor_prompt_asks_for_anchor() -> None:
    question = example("oss_selection")
    question.seek = "anchor"
    text = render_prompt(question).text
    assert "anchor_image_id" in text and "target_image_id" not in text


def test_image_budget_and_long_side() -> None:
    question = example("memory_retrieval_unverifiable")
    question = replace(question, images=question.images * 12, image_ids=list(range(48)))
    spec = render_prompt(question, PromptConfig(max_images=6, long_side=200))
    assert len(spec.images) == 6
    assert all(max(im.size) <= 200 for im in spec.images)
    good = example("good_views")
    good = replace(good, images=good.images * 12, image_ids=list(range(48)))
    spec = render_prompt(good, PromptConfig(max_images=6))
    assert len(spec.images) <= 6  # the reference image counts against the budget


def test_good_views_without_reference_sends_only_candidates() -> None:
    question = replace(example("good_views"), reference=None, reference_box=None)
    spec = render_prompt(question)
    assert len(spec.images) == 1 and "refer" not in spec.text
