"""Chat prompts for every typed VLM question (our own wording, the paper's JSON fields).

``render_prompt(question)`` turns a question into a ``PromptSpec``: a system
message, the user text, and the images to attach (frames stitched into
id-labelled grids, boxes drawn, ...). The JSON fields each prompt asks for are
the ones ``cgb.perception.parsing`` reads. Feedback from an invalid earlier
answer (``question.feedback``) is appended on a re-ask.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from PIL import Image

from cgb.perception import questions as q
from cgb.perception.parsing import valid_ids_text
from cgb.perception.stitching import annotate_boxes, draw_reference_box, shrink_to, stitch

SYSTEM = (
    "You assist a robot that looks for objects in indoor rooms. You read photos carefully, "
    "reason about what they show, and always answer with exactly one JSON object and nothing "
    "outside it."
)


@dataclass
class PromptSpec:
    """What a chat backend sends for one question."""

    system: str
    text: str
    images: list[Image.Image] = field(default_factory=list)
    """Images to attach after the text, in order (RGB, longer side <= ``long_side``)."""


@dataclass(frozen=True)
class PromptConfig:
    """How images are prepared."""

    max_images: int = 6
    """At most this many images per call (stitched grids count once)."""
    long_side: int = 2048
    """Longer side of every attached image, pixels (never enlarged)."""


_GRID_NOTE = (
    "Each view carries its id number in a black box in its upper-left corner. To save space, "
    "several views may be tiled into one picture; read the ids, not the picture order. Views with "
    "neighbouring ids were taken one after the other."
)


def _views(question: q.ImageQuestion, cfg: PromptConfig) -> tuple[list[Image.Image], str]:
    images = stitch(question.images, question.image_ids, max_images=cfg.max_images, long_side=cfg.long_side)
    line = (
        f"You are given {len(question.image_ids)} views (ids: {valid_ids_text(question.image_ids)}). "
        "Use only these ids in your answer; use -1 where the answer is 'none'."
    )
    return images, line


#: The JSON fields each prompt asks for, with the example value it shows (a JSON literal), by
#: question kind (``oss_selection:anchor`` when an OSS selection seeks the anchor). ``parsing`` reads
#: these fields and ``schemas`` builds each kind's JSON schema from them.
ANSWER_FIELDS: dict[str, tuple[tuple[str, str], ...]] = {
    "query_analysis": (
        ("reasoning", '"how you split the description"'),
        ("target_class", '"chair"'),
        ("anchor_classes", '["table"]'),
        ("relation", '"closest to"'),
        ("conditions", '["wooden"]'),
    ),
    "query_classification": (
        ("reasoning", '"which relation the description uses"'),
        ("verifiable", "true"),
    ),
    "memory_retrieval_unverifiable": (
        ("reasoning", '"why you chose these views"'),
        ("selected_image_ids", "[12, 3, 27]"),
        ("unique_question", "5"),
    ),
    "memory_retrieval_verifiable": (
        ("reasoning", '"how you searched, and which views you compared"'),
        ("find_or_not", "true"),
        ("target_image_id", "4"),
        ("anchor_image_id", "6"),
        ("extended_description", '"a grey chair in the right half of the view"'),
        ("unique_question", "4"),
    ),
    "oss_selection:anchor": (
        ("reasoning", '"which views show the anchor"'),
        ("anchor_image_id", "12"),
        ("extended_description", '"a wooden table in the middle of the view"'),
    ),
    "oss_selection": (
        ("reasoning", '"how you identified the target"'),
        ("target_image_id", "7"),
        ("reference_image_ids", "[6, 8]"),
        ("extended_description", '"a red box with a black stripe"'),
        ("extended_description_withposition", '"a red box in the lower-left part of the view"'),
    ),
    "relation_parsing": (
        ("reasoning", '"up"'),
    ),
    "sras_target_choice": (
        ("reasoning", '"how you identified the target"'),
        ("target_image_id", "3"),
        ("reference_image_ids", "[2, 4]"),
        ("extended_description", '"a small white lamp"'),
        ("extended_description_withposition", '"a small white lamp at the top centre of the view"'),
    ),
    "compare": (
        ("reasoning", '"what you compared"'),
        ("images_same_or_not", "true"),
    ),
    "fallback": (
        ("reasoning", '"what you found in each step"'),
        ("match_query_id", "12"),
        ("object_image_id", "-1"),
        ("extended_description", '"a red box in the lower-left part of the view"'),
    ),
    "good_views": (
        ("reasoning_process", '"why these views"'),
        ("image_ids", "[2, 4, 5]"),
    ),
    "box_choice": (
        ("reasoning", '"which candidates are of the class, and why you chose this one"'),
        ("object_id", "0"),
    ),
    "size_limit": (
        ("reasoning", '"whether the class is large, and whether the object is complete"'),
        ("large", "false"),
        ("cut_off", "false"),
        ("limit", "false"),
    ),
    "image_selection": (
        ("reasoning", '"how you located the target across views"'),
        ("target_image_id", "5"),
        ("reference_image_ids", "[4, 9]"),
        ("extended_description", '"a black office chair"'),
        ("extended_description_withposition", '"a black office chair at the left edge of the view"'),
    ),
    "category_judge": (
        ("reasoning", '"short"'),
        ("matching", '["<each matching label>"]'),
    ),
}


def answer_fields(question: q.Question) -> tuple[tuple[str, str], ...]:
    """The (field, example JSON literal) pairs the prompt of ``question`` asks for."""
    if isinstance(question, q.OSSSelection) and question.seek == "anchor":
        return ANSWER_FIELDS["oss_selection:anchor"]
    return ANSWER_FIELDS[question.kind]


def _json(fields: tuple[tuple[str, str], ...]) -> str:
    body = ",\n".join(f'  "{name}": {hint}' for name, hint in fields)
    return "Answer with a JSON object of this form (the values are only examples):\n{\n" + body + "\n}"


def _query_analysis(question: q.QueryAnalysis, cfg: PromptConfig) -> tuple[str, list[Image.Image]]:
    text = (
        "A person describes one object in a room so that a robot can find it. Break the description "
        "into parts.\n"
        f"Description: \"{question.query}\"\n"
        "The target is the object being described; anchors are the other objects it is located by "
        "(one, or two for 'between'). Use short lowercase class names as written in the description. "
        "The relation is the spatial phrase linking target and anchor(s) (e.g. 'closest to', "
        "'on', 'under', 'between'). Conditions are any further properties the description states "
        "(colour, size, shape, state), one short phrase each.\n"
        + _json(ANSWER_FIELDS["query_analysis"])
    )
    return text, []


def _classification(question: q.QueryClassification, cfg: PromptConfig) -> tuple[str, list[Image.Image]]:
    text = (
        "Decide whether a description of an object can be checked in a single photo.\n"
        f"Description: \"{question.query}\"\n"
        "It is verifiable when the relation can be confirmed by looking at target and anchor together "
        "in one view: the target is on, above, below, under, supporting or supported by the anchor. "
        "It is not verifiable when it needs a comparison with every other object of the class across "
        "the room: closest, nearest, farthest, or between two anchors.\n"
        + _json(ANSWER_FIELDS["query_classification"])
    )
    return text, []


def _unverifiable(question: q.UnverifiableRetrieval, cfg: PromptConfig) -> tuple[str, list[Image.Image]]:
    images, ids_line = _views(question, cfg)
    text = (
        "These views were recorded by a camera moving through a room. " + _GRID_NOTE + "\n"
        f"The robot will later look for \"{question.query}\"; for now it needs good views of the anchor.\n"
        f"The anchor object class is: {question.anchor_class}. Pick the 3 views that show the "
        f"{question.anchor_class} most clearly; when several views are nearly identical keep only the "
        "sharpest of them, so that the 3 views are different. Separately, as an independent question, "
        f"name the single view that shows an object of class {question.target_class} most clearly "
        "(-1 if no view shows one).\n"
        + _json(ANSWER_FIELDS["memory_retrieval_unverifiable"])
        + "\nIds are plain numbers as drawn in the views, without leading zeros or suffixes.\n"
        + ids_line
    )
    return text, images


def _verifiable(question: q.VerifiableRetrieval, cfg: PromptConfig) -> tuple[str, list[Image.Image]]:
    images, ids_line = _views(question, cfg)
    text = (
        "You are searching a room for one object. The views were taken from a video of the room. "
        + _GRID_NOTE + "\n"
        f"Description of the object: \"{question.query}\"\n"
        f"Target class: {question.target_class}. Anchor class: {question.anchor_class}.\n"
        "First, look for a view in which the target stands in the described relation to the anchor; "
        "if there is one, set find_or_not to true and give that view as target_image_id. The relation "
        "may be only partly visible and the description may be imperfect: pick the object most likely "
        "meant. If no view fits, set find_or_not to false and target_image_id to -1. Also give the view "
        "in which the anchor is clearest, and describe the target you found (colour, where it is in the "
        "view). Independently of the description, also give the view that shows an object of class "
        f"{question.target_class} most clearly (-1 if none).\n"
        + _json(ANSWER_FIELDS["memory_retrieval_verifiable"])
        + "\n" + ids_line
    )
    return text, images


def _oss(question: q.OSSSelection, cfg: PromptConfig) -> tuple[str, list[Image.Image]]:
    images, ids_line = _views(question, cfg)
    intro = (
        "The camera turned a full circle on one spot and took these views in order. " + _GRID_NOTE + "\n"
        f"Description of the object to find: \"{question.query}\"\n"
        f"Target class: {question.target_class}. Anchor class: {question.anchor_class}.\n"
    )
    if question.seek == "anchor":
        text = intro + (
            f"Find the views that clearly show the anchor, a {question.anchor_class}, and give the "
            "smallest id among them (-1 if no view shows it clearly). Describe the anchor as seen there.\n"
            + _json(ANSWER_FIELDS["oss_selection:anchor"])
        )
    else:
        text = intro + (
            "Find the view that shows the described target most clearly and completely. The description "
            "may not be checkable in one view and may be slightly wrong: choose the object most likely "
            "meant, and if it appears in several views, the view where it is seen best. Use -1 only if "
            "no view shows an object of the target class.\n"
            + _json(ANSWER_FIELDS["oss_selection"])
        )
    return text + "\n" + ids_line, images


def _relation(question: q.RelationParsing, cfg: PromptConfig) -> tuple[str, list[Image.Image]]:
    text = (
        "Read a description of an object's place and say in which direction from the anchor object "
        "the target lies.\n"
        f"Description: \"{question.query}\"\n"
        "Choose one word:\n"
        "- up: the target is above the anchor, or on / on top of / lying on it;\n"
        "- down: the target is below or under the anchor, or supports it (the anchor is on the target);\n"
        "- near: the target is close to / next to / nearest to the anchor;\n"
        "- far: the target is far / farthest from the anchor;\n"
        "- between: the target is between two anchors.\n"
        "Put the word in the field \"reasoning\".\n"
        + _json(ANSWER_FIELDS["relation_parsing"])
    )
    return text, []


def _sras(question: q.SRASTargetChoice, cfg: PromptConfig) -> tuple[str, list[Image.Image]]:
    images, ids_line = _views(question, cfg)
    text = (
        f"The camera looked around near a {question.anchor_class} (the anchor) and took these views "
        "in order. " + _GRID_NOTE + "\n"
        f"Description of the object to find: \"{question.query}\"\n"
        f"Target class: {question.target_class}.\n"
        "Give the view in which the described target is seen most clearly and completely. The "
        "description may be imperfect: choose the object most likely meant, and make your best guess "
        "rather than giving up; the target usually appears in several views, pick the best one.\n"
        + _json(ANSWER_FIELDS["sras_target_choice"])
        + "\n" + ids_line
    )
    return text, images


def _compare(question: q.Compare, cfg: PromptConfig) -> tuple[str, list[Image.Image]]:
    images = [
        *stitch([question.before], [1], max_images=1, long_side=cfg.long_side),
        *stitch([question.after], [2], max_images=1, long_side=cfg.long_side),
    ]
    text = (
        f"Two photos, labelled 1 and 2, were taken from exactly the same camera position at different "
        f"times. Object class: {question.object_class}. Decide whether the {question.object_class} seen "
        "in photo 1 is at the same place in photo 2. Because the camera did not move, an object that "
        "stayed put appears at the same spot in both photos. Answer false if it is elsewhere in photo 2 "
        "or missing from photo 2.\n"
        + _json(ANSWER_FIELDS["compare"])
    )
    return text, images


def _fallback(question: q.FallbackChoice, cfg: PromptConfig) -> tuple[str, list[Image.Image]]:
    images, ids_line = _views(question, cfg)
    text = (
        "The camera turned around on one spot and took these views in order. " + _GRID_NOTE + "\n"
        f"Description of the object to find: \"{question.query}\"\n"
        f"Target class: {question.target_class}.\n"
        "Step 1: find a view that shows, clearly and completely, a target that fits the description; "
        "give it as match_query_id (else -1). Step 2: only if step 1 found nothing, ignore the "
        f"description and give the view that shows any {question.target_class} most clearly as "
        "object_image_id (else -1). If step 1 succeeded, object_image_id is -1.\n"
        + _json(ANSWER_FIELDS["fallback"])
        + "\n" + ids_line
    )
    return text, images


def _good_views(question: q.GoodViews, cfg: PromptConfig) -> tuple[str, list[Image.Image]]:
    budget = cfg.max_images
    images: list[Image.Image] = []
    ref_note = ""
    if question.reference is not None and question.reference_box is not None:
        images.append(shrink_to(draw_reference_box(question.reference, question.reference_box), cfg.long_side))
        budget -= 1
        ref_note = (
            "The first picture is the reference: the object is inside the green box, and the picture is "
            "marked 'refer' in red in its upper-left corner. "
        )
    images += stitch(question.images, question.image_ids, max_images=max(1, budget), long_side=cfg.long_side)
    text = (
        f"The camera circled around one {question.target_class} and took the candidate views. " + ref_note
        + _GRID_NOTE + "\n"
        f"Choose up to {question.max_views} candidate views (3 is usually enough) that show this same "
        f"{question.target_class} most clearly and completely, best first.\n"
        + _json(ANSWER_FIELDS["good_views"])
        + f"\nCandidate view ids: {valid_ids_text(question.image_ids)}."
    )
    return text, images


def _box_choice(question: q.BoxChoice, cfg: PromptConfig) -> tuple[str, list[Image.Image]]:
    n = len(question.detections)
    image = shrink_to(annotate_boxes(question.image, question.detections), cfg.long_side)
    anchor = f" Anchor class: {question.anchor_class}." if question.anchor_class else ""
    desc = f"\nWhat was seen of the target before: \"{question.description}\"" if question.description else ""
    text = (
        f"The picture shows {n} candidate objects, each with a number (white on black) at its centre "
        f"and a coloured outline.\nDescription of the object to find: \"{question.query}\"\n"
        f"Target class: {question.target_class}.{anchor}{desc}\n"
        f"First decide which candidates really are a {question.target_class}; then, among those, pick the "
        "one that best fits the description (including where it is in the picture). Always give one "
        "number, the one you are most confident about.\n"
        + _json(ANSWER_FIELDS["box_choice"])
        + f"\nValid numbers: 0 to {n - 1}."
    )
    return text, [image]


def _size_limit(question: q.SizeLimit, cfg: PromptConfig) -> tuple[str, list[Image.Image]]:
    image = shrink_to(draw_reference_box(question.image, question.box, label=""), cfg.long_side)
    text = (
        f"The picture shows a {question.target_class} inside a green box. Answer two things. large: is a "
        f"{question.target_class} a bulky kind of object (bed, sofa, wardrobe, cabinet, shelf, table and "
        "the like)? cut_off: does the object run past the picture's border or look incomplete? Set limit to "
        "true if either is true.\n"
        + _json(ANSWER_FIELDS["size_limit"])
    )
    return text, [image]


def _image_selection(question: q.ImageSelection, cfg: PromptConfig) -> tuple[str, list[Image.Image]]:
    images, ids_line = _views(question, cfg)
    anchors = ", ".join(question.anchor_classes) or "none"
    text = (
        "These views were taken in one room. " + _GRID_NOTE + "\n"
        f"Description of the object to find: \"{question.query}\"\n"
        f"Target class: {question.target_class}. Anchor class(es): {anchors}.\n"
        "Reason across the views about where the objects are, find the object the description means, "
        "and give the view that shows it most clearly, together with other views that helped. Use -1 "
        "only if no view shows the target class.\n"
        + _json(ANSWER_FIELDS["image_selection"])
        + "\n" + ids_line
    )
    return text, images


def _category(question: q.CategoryJudge, cfg: PromptConfig) -> tuple[str, list[Image.Image]]:
    cands = ", ".join(f'"{c}"' for c in question.candidates)
    text = (
        f"Which of these object labels name the same kind of object as \"{question.target_class}\" "
        f"(synonyms or the same thing in other words)? Labels: {cands}.\n"
        + _json(ANSWER_FIELDS["category_judge"])
        + "\nCopy matching labels exactly; give [] if none matches."
    )
    return text, []


BUILDERS: dict[str, Callable[..., tuple[str, list[Image.Image]]]] = {
    q.QueryAnalysis.kind: _query_analysis,
    q.QueryClassification.kind: _classification,
    q.UnverifiableRetrieval.kind: _unverifiable,
    q.VerifiableRetrieval.kind: _verifiable,
    q.OSSSelection.kind: _oss,
    q.RelationParsing.kind: _relation,
    q.SRASTargetChoice.kind: _sras,
    q.Compare.kind: _compare,
    q.FallbackChoice.kind: _fallback,
    q.GoodViews.kind: _good_views,
    q.BoxChoice.kind: _box_choice,
    q.SizeLimit.kind: _size_limit,
    q.ImageSelection.kind: _image_selection,
    q.CategoryJudge.kind: _category,
}


def render_prompt(question: q.Question, config: PromptConfig | None = None) -> PromptSpec:
    """System text, user text and images for ``question`` (feedback appended on a re-ask)."""
    builder = BUILDERS.get(question.kind)
    if builder is None:
        raise TypeError(f"render_prompt: no prompt for question kind {question.kind!r}")
    text, images = builder(question, config or PromptConfig())
    if question.feedback:
        text += "\n\nThis is a repeated attempt. " + question.feedback.strip()
    return PromptSpec(system=SYSTEM, text=text, images=images)
