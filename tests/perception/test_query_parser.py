"""The query parser against ReferIt3D's Sr3D phrasings (not against our own description generator).

The templates and relation words (``tests/sr3d_templates.py``) and the class
names below are transcribed from ReferIt3D's Sr3D generator (referit3d/referit3d,
``referit3d/data/language/sr3d/references_to_human_language.json`` and
``referit3d/data_generation/sr3d/reference.py``): sentence frames with
``%target%``, ``%target_verb%`` (is/are by the class's number),
``%relation%``, ``%anchor%``, ``%anchor_2%`` and the pronoun slots. The
variants after them (word order, adjectives, plurals, other relation words)
are written by hand from how people rephrase those sentences.
"""

from __future__ import annotations

import itertools

import pytest

import cgb.perception as perception
from cgb.perception import parse_query, same_category
from cgb.perception.query import RELATIONS, normalize_category
from tests.sr3d_templates import SR3D_COARSE, SR3D_RELATIONS, sr3d_sentences

# Sr3D's sentence frames by the sets this test draws from (transcribed once, in tests/sr3d_templates.py).
FRAMES = {
    "support": sr3d_sentences("support", []),
    "supporting_with": sr3d_sentences("support", ["SUPPORTING_RELATION"]),
    "vertical": sr3d_sentences("vertical", []),
    "horizontal": sr3d_sentences("horizontal", ["NOT_NEXT_TO"]),
    "next_to": sr3d_sentences("horizontal", ["NEXT_TO"]),
    "between": sr3d_sentences("between"),
}

# Our relation name -> (the template set of FRAMES it uses, Sr3D's words "a/b/c"), in Sr3D's order.
RELATION_WORDS = {sr3d.replace("-", "_"): (SR3D_COARSE[sr3d], words) for sr3d, words in SR3D_RELATIONS.items()}

# Sr3D class names (its verb_index: 0 = singular "is", 1 = plural "are"), multi-word ones included.
SR3D_CLASSES = {
    "desk": 0, "curtain": 0, "end table": 0, "coffee table": 0, "couch": 0, "office chair": 0,
    "radiator": 0, "door": 0, "picture": 0, "lamp": 0, "trash can": 0, "cabinets": 1,
    "kitchen cabinets": 1, "cabinet": 0, "table": 0, "stool": 0, "shoes": 1, "recycling bin": 0,
    "bag": 0, "telephone": 0, "backpack": 0, "microwave": 0, "sink": 0, "mirror": 0, "toilet": 0,
    "towel": 0, "chair": 0, "whiteboard": 0, "window": 0, "monitor": 0, "printer": 0,
    "keyboard": 0, "computer tower": 0, "shelf": 0, "toilet paper": 0, "books": 1, "bookshelf": 0,
    "kitchen counter": 0, "paper towel dispenser": 0, "oven": 0, "plant": 0, "coffee maker": 0,
    "file cabinet": 0, "ottoman": 0, "bed": 0, "laundry hamper": 0, "blanket": 0, "dresser": 0,
    "wardrobe closet": 0, "armchair": 0, "laptop": 0, "doors": 1, "suitcase": 0, "nightstand": 0,
    "bench": 0, "sofa chair": 0, "bathroom cabinet": 0, "tv stand": 0, "bathroom vanity": 0,
    "bathtub": 0, "shower curtain": 0, "counter": 0, "refrigerator": 0, "stove": 0,
    "water cooler": 0, "bulletin board": 0, "stairs": 1, "closet doors": 1, "storage bin": 0,
    "box": 0, "pillow": 0, "clothes dryer": 0, "curtains": 1, "blinds": 1, "rack": 0,
    "projector screen": 0, "dining table": 0, "fireplace": 0, "washing machine": 0, "piano": 0,
    "kitchen island": 0, "mattress": 0, "tv": 0, "clock": 0, "basket": 0, "dishwasher": 0,
    "mini fridge": 0, "seat": 0,
}  # fmt: skip
_NAMES = sorted(SR3D_CLASSES)


def _fill(frame: str, target: str, anchors: list[str], relation_words: str = "") -> str:
    plural = SR3D_CLASSES[target]
    s = frame.replace("%target_verb%", ("is", "are")[plural])
    s = s.replace("%target_object_pronoun%", ("it", "them")[plural])
    s = s.replace("%target_possessive_pronoun%", ("its", "their")[plural])
    s = s.replace("%anchor_article%", "an" if anchors[0][0] in "aeiou" else "a")
    s = s.replace("%relation%", relation_words).replace("%target%", target)
    s = s.replace("%anchor_2%", anchors[-1]).replace("%anchor%", anchors[0])
    return s


def _sr3d_rows() -> list[tuple[str, str, list[str], str]]:
    """Every Sr3D frame x relation word, each with its own classes from Sr3D's vocabulary."""
    pairs = itertools.cycle(
        (t, a, b) for t, a, b in zip(_NAMES, _NAMES[7:] + _NAMES[:7], _NAMES[23:] + _NAMES[:23],
                                     strict=True)
    )
    rows = []
    for relation, (tset, words) in RELATION_WORDS.items():
        for word in words.split("/"):
            for frame in FRAMES[tset]:
                t, a, _ = next(pairs)
                rows.append((_fill(frame, t, [a], word), t, [a], relation))
    for frame in FRAMES["supporting_with"]:
        t, a, _ = next(pairs)
        rows.append((_fill(frame, t, [a]), t, [a], "supporting"))
    for frame in FRAMES["next_to"]:
        t, a, _ = next(pairs)
        rows.append((_fill(frame, t, [a]), t, [a], "closest"))
    for frame in FRAMES["between"]:
        for _ in range(3):
            t, a, b = next(pairs)
            rows.append((_fill(frame, t, [a, b]), t, [a, b], "between"))
    return rows


SR3D_ROWS = _sr3d_rows()

# Rephrasings people write, in the spirit of the Sr3D sentences (hand-written).
VARIANTS: list[tuple[str, str, list[str], str]] = [
    # verbs and punctuation
    ("Pick the chair that is near the desk.", "chair", ["desk"], "closest"),
    ("Locate the lamp that is above the bed!", "lamp", ["bed"], "above"),
    ("please find the towel that is on the sink", "towel", ["sink"], "supported_by"),
    ("Can you find the pillow that is lying on the couch?", "pillow", ["couch"], "supported_by"),
    ("identify the monitor that is on top of the desk", "monitor", ["desk"], "supported_by"),
    ("the backpack that is placed on the chair", "backpack", ["chair"], "supported_by"),
    ("select the laptop placed on top of the table", "laptop", ["table"], "supported_by"),
    ("the book resting on the shelf", "book", ["shelf"], "supported_by"),
    ("the cup sitting on the kitchen counter", "cup", ["kitchen counter"], "supported_by"),
    ("the plant standing on the dresser", "plant", ["dresser"], "supported_by"),
    ("the pillow supported by the bed", "pillow", ["bed"], "supported_by"),
    # without "that is"
    ("the chair closest to the table", "chair", ["table"], "closest"),
    ("the chair nearest to the table", "chair", ["table"], "closest"),
    ("the stool nearest the counter", "stool", ["counter"], "closest"),
    ("the office chair farthest from the door", "office chair", ["door"], "farthest"),
    ("the trash can furthest from the bed", "trash can", ["bed"], "farthest"),
    ("the cup on the table", "cup", ["table"], "supported_by"),
    ("the lamp over the nightstand", "lamp", ["nightstand"], "above"),
    ("the box beneath the table", "box", ["table"], "below"),
    ("the bag underneath the desk", "bag", ["desk"], "below"),
    ("the shoes under the bed", "shoes", ["bed"], "below"),
    ("the stool between the sofa and the armchair", "stool", ["sofa", "armchair"], "between"),
    ("the table supporting the lamp", "table", ["lamp"], "supporting"),
    ("the shelf under and supporting the tv", "shelf", ["tv"], "supporting"),
    ("the nightstand that supports the lamp", "nightstand", ["lamp"], "supporting"),
    ("the desk holding up the monitor", "desk", ["monitor"], "supporting"),
    # "which" / "that are" / located
    ("the pillow which is lying on the bed", "pillow", ["bed"], "supported_by"),
    ("the chair which is located close to the window", "chair", ["window"], "closest"),
    ("the table that is located far away from the door", "table", ["door"], "farthest"),
    ("the picture that is positioned above the couch", "picture", ["couch"], "above"),
    ("the kitchen cabinets that are over the counter", "kitchen cabinets", ["counter"], "above"),
    ("cabinets that are over the counter", "cabinets", ["counter"], "above"),
    ("the curtains that are closer to the bed", "curtains", ["bed"], "closest"),
    ("the shoes that are beneath the bench", "shoes", ["bench"], "below"),
    ("the doors that are far from the window", "doors", ["window"], "farthest"),
    ("find the books that are on top of the desk", "books", ["desk"], "supported_by"),
    ("the chairs that are in the middle of the table and the tv", "chairs", ["table", "tv"], "between"),
    # plural nouns without the template
    ("chairs near the table", "chairs", ["table"], "closest"),
    ("the pillows on the sofa", "pillows", ["sofa"], "supported_by"),
    ("the boxes under the shelves", "boxes", ["shelves"], "below"),
    # extra adjectives (they become conditions, not part of the class)
    ("the big brown chair that is near the white table", "chair", ["table"], "closest"),
    ("find the small wooden end table that is close to the couch", "end table", ["couch"], "closest"),
    ("the tall lamp that is far from the square table", "lamp", ["table"], "farthest"),
    ("the tall lamp that is far from the round table", "lamp", ["round table"], "farthest"),  # a 3RScan label
    ("the black office chair closest to the large desk", "office chair", ["desk"], "closest"),
    ("the red pillow lying on the grey sofa", "pillow", ["sofa"], "supported_by"),
    ("the light brown box that is under the wooden desk", "box", ["desk"], "below"),
    ("choose the white trash can that is next to the kitchen counter", "trash can", ["kitchen counter"],
     "closest"),
    ("the little plant on top of the old dresser", "plant", ["dresser"], "supported_by"),
    ("the other stool between the blue chair and the tall lamp", "stool", ["chair", "lamp"], "between"),
    # multi-word classes on both sides
    ("the trash can that is close to the end table", "trash can", ["end table"], "closest"),
    ("the end table that is beside the sofa chair", "end table", ["sofa chair"], "closest"),
    ("the kitchen cabinets that are above the kitchen counter", "kitchen cabinets", ["kitchen counter"],
     "above"),
    ("the paper towel dispenser that is over the trash can", "paper towel dispenser", ["trash can"],
     "above"),
    ("the computer tower that is under the desk", "computer tower", ["desk"], "below"),
    ("the coffee table between the tv stand and the couch", "coffee table", ["tv stand", "couch"],
     "between"),
    ("the toilet paper that is near the toilet", "toilet paper", ["toilet"], "closest"),
    ("the laundry hamper far away from the washing machine", "laundry hamper", ["washing machine"],
     "farthest"),
    # "with ... on top" and "has ... on it"
    ("find the desk with a laptop on top of it", "desk", ["laptop"], "supporting"),
    ("the table with a lamp on it", "table", ["lamp"], "supporting"),
    ("the nightstand that has a clock on top of it", "nightstand", ["clock"], "supporting"),
    ("the shelves with some books on them", "shelves", ["books"], "supporting"),
    ("the kitchen cabinets with a microwave on top of them", "kitchen cabinets", ["microwave"],
     "supporting"),
    ("the dresser with the tv on its top", "dresser", ["tv"], "supporting"),
    # word order
    ("close to the door, choose the chair", "chair", ["door"], "closest"),
    ("far from the window, select the table", "table", ["window"], "farthest"),
    ("on the bed, find the pillow", "pillow", ["bed"], "supported_by"),
    ("between the bed and the desk, pick the lamp", "lamp", ["bed", "desk"], "between"),
    ("of the chairs, pick the one closest to the desk", "chairs", ["desk"], "closest"),
    ("from the stools, choose the one that is farthest from the counter", "stools", ["counter"],
     "farthest"),
    ("the table that the lamp is on", "table", ["lamp"], "supporting"),
    ("the bed that the shelf is above", "bed", ["shelf"], "below"),
    ("the bed that is underneath the shelf", "bed", ["shelf"], "below"),
    ("the door that is in the middle of the curtain and the sink", "door", ["curtain", "sink"], "between"),
    ("select the table that is close to the door", "table", ["door"], "closest"),
    ("choose the window that is far away from the shoes", "window", ["shoes"], "farthest"),
    ("the chair in between the bed and the wardrobe", "chair", ["bed", "wardrobe"], "between"),
    ("the rug in the centre of the sofa and the tv", "rug", ["sofa", "tv"], "between"),
    # class names that are also ordinary words (3RScan's "can", "glass", "light")
    ("the can that is on top of the dresser", "can", ["dresser"], "supported_by"),
    ("can you find the can near the desk", "can", ["desk"], "closest"),
    ("the watering can that is far from the plant", "watering can", ["plant"], "farthest"),
    ("the glass on the table", "glass", ["table"], "supported_by"),
    ("the light that is above the bed", "light", ["bed"], "above"),
]

TABLE = SR3D_ROWS + VARIANTS


def test_the_table_is_large_and_covers_every_relation():
    assert len(SR3D_ROWS) >= 100 and len(TABLE) >= 180
    assert {r[3] for r in TABLE} == set(RELATIONS)


@pytest.mark.parametrize(("utterance", "target", "anchors", "relation"), TABLE)
def test_parse_sr3d_phrasings(utterance, target, anchors, relation):
    p = parse_query(utterance)
    assert p is not None, utterance
    assert (p.target, p.anchors, p.relation) == (target, anchors, relation), utterance


def test_adjectives_become_conditions():
    p = parse_query("the big brown chair that is near the white table")
    assert p is not None and p.conditions == ["big", "brown", "white"]
    assert parse_query("the chair near the table").conditions == []  # type: ignore[union-attr]


@pytest.mark.parametrize(
    "utterance",
    ["", "   ", "closest to the table", "the chair closest to", "the lamp between the bed", "on top of it"],
)
def test_queries_without_a_readable_split(utterance):
    assert parse_query(utterance) is None


def test_a_class_without_relation():
    p = parse_query("the red chair")
    assert p is not None and (p.target, p.anchors, p.relation, p.conditions) == ("chair", [], None, ["red"])


@pytest.mark.parametrize(
    ("a", "b", "same"),
    [
        ("Chairs", "chair", True),
        ("couch", "sofa", True),
        ("kitchen cabinets", "kitchen cabinet", True),
        ("zigzag table", "table", True),  # an unknown name compares by its head noun
        ("trash can", "trash bin", True),
        ("chair", "table", False),
        ("office chair", "chair", False),
        ("xyzzy", "plugh", False),
        ("", "", False),
    ],
)
def test_same_category(a, b, same):
    assert same_category(a, b) is same


def test_every_3rscan_label_maps_to_its_category():
    from cgb.scenes import categories  # the shipped 528 -> 225 table

    table = categories.mapping()
    assert len(table) >= 500
    for label, category in table.items():
        assert normalize_category(label) == category, label


def test_normalize_unknown_names():
    assert normalize_category("Wooden Gizmos!") == "wooden gizmo"


def test_exported_from_perception():
    assert perception.parse_query is parse_query and perception.same_category is same_category
