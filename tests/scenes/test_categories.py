from __future__ import annotations

from cgb.scenes import categories as C

SYNTHETIC_LABELS = [
    "chair", "table", "trash can", "nightstand", "tv", "monitor", "plant", "vase", "book", "cup",
    "pillow", "lamp", "shelf", "cabinet", "bed", "sofa", "desk", "armchair", "stool", "wardrobe",
    "radiator", "picture", "clock", "bottle", "keyboard", "rug", "curtain", "fireplace", "sink",
    "counter", "refrigerator", "oven", "box",
]


def test_mapping_size_and_merges():
    m = C.mapping()
    assert len(m) >= 600
    assert 180 <= len(C.categories()) <= 260
    assert C.category_of("Couch") == "sofa"
    assert C.category_of("  coffee   TABLE ") == "coffee table"
    assert C.category_of("bookcase") == "bookshelf"
    assert C.category_of("fridge") == "refrigerator"
    assert C.category_of("wall /other room") == "wall"


def test_synthetic_labels_identity():
    for label in SYNTHETIC_LABELS:
        assert C.category_of(label) == label, label


def test_plural_fallback_and_unknown_recorded():
    C.clear_unknown_labels()
    assert C.category_of("nightstands") == "nightstand"
    assert C.category_of("flux capacitor") == C.UNKNOWN
    assert C.category_of("Flux  Capacitor") == C.UNKNOWN
    assert C.unknown_labels() == {"flux capacitor": 2}
    assert C.find_unknown(["chair", "zorb", "Zorb"]) == ["zorb"]
    C.clear_unknown_labels()
    assert C.unknown_labels() == {}


def test_class_lists_are_categories():
    cats = C.categories()
    for name in ("LARGE_CATEGORIES", "CAN_SUPPORT", "CANNOT_BE_SUPPORTED",
                 "EXCLUDED_ANCHORS_VERTICAL"):
        missing = getattr(C, name) - cats
        assert not missing, (name, missing)
    assert C.STRUCTURE == {"wall", "floor", "ceiling"}
    assert not C.referable("wall") and not C.referable(C.UNKNOWN) and C.referable("chair")
    assert {"fireplace", "tv"} <= C.LARGE_CATEGORIES
    assert {"cup", "book", "bottle", "towel"} <= C.EXCLUDED_ANCHORS_HORIZONTAL
