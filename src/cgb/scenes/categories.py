"""Merged object categories: raw 3RScan (and synthetic) labels -> ~225 classes.

3RScan annotates 528 raw labels with many synonyms and plurals ("couch",
"sofa", "sofas"). The paper merges them into 225 categories but does not
publish its mapping, so ``cgb`` defines its own in the versioned data file
``cgb/data/categories.csv`` (columns ``raw_label,category``; labels
normalised: lower case, single spaces). The synthetic generator's labels are
category names and map to themselves.

A label missing from the file maps to ``UNKNOWN`` and is recorded, so a build
can report it; it is never dropped silently. The class lists below are the
ReferIt3D/Sr3D style rules the description generator applies.
"""

from __future__ import annotations

import csv
from collections import Counter
from collections.abc import Iterable
from functools import cache
from importlib import resources

from cgb.scenes.model import STRUCTURE_LABELS

#: Version of the mapping and the class lists; goes into benchmark manifests.
CATEGORY_VERSION = "cgb-categories-1"

#: Category of a label the mapping does not know.
UNKNOWN = "unknown"

#: Room structure: never a target or an anchor.
STRUCTURE = frozenset(STRUCTURE_LABELS)

#: Categories too vague to name in a description (besides ``UNKNOWN``).
VAGUE = frozenset({"object", UNKNOWN})

#: Large or frequent classes that serve as anchors even when they are not
#: target classes (the paper's "24 others", e.g. fireplace, tv).
LARGE_CATEGORIES = frozenset({
    "bed", "sofa", "wardrobe", "cabinet", "kitchen cabinet", "shelf", "bookshelf",
    "table", "desk", "counter", "tv", "fireplace", "refrigerator", "door", "window",
    "radiator", "curtain", "bathtub", "toilet", "sink", "dresser", "piano",
    "washing machine", "stove",
})

#: Classes with a top surface other objects rest on (anchors of ``supported_by``,
#: targets of ``supporting``).
CAN_SUPPORT = frozenset({
    "table", "coffee table", "side table", "nightstand", "desk", "counter", "cabinet",
    "kitchen cabinet", "bathroom cabinet", "dresser", "dressing table", "shelf",
    "bookshelf", "wall unit", "highboard", "lowboard", "showcase", "tv stand", "stand",
    "rack", "shoe rack", "bed", "mattress", "sofa", "armchair", "chair", "office chair",
    "stool", "ottoman", "bench", "beanbag", "windowsill", "wardrobe", "refrigerator",
    "washing machine", "dishwasher", "stove", "oven", "microwave", "box", "crate",
    "radiator", "fireplace", "toilet", "bathtub", "sink", "piano", "cleaning cart",
    "baby changing table", "plate", "massage table", "garden furniture", "easel",
})

#: Classes that stand on the floor or are fixed to the building, so never
#: "on" another object (targets of ``supported_by``, anchors of ``supporting``).
CANNOT_BE_SUPPORTED = frozenset({
    "bed", "sofa", "wardrobe", "door", "door frame", "window", "window frame",
    "windowsill", "radiator", "fireplace", "refrigerator", "counter", "kitchen cabinet",
    "bathtub", "shower", "shower wall", "toilet", "bidet", "stairs", "railing", "pillar",
    "pipe", "baseboard", "niche", "curtain", "shower curtain", "blinds", "rug", "doormat",
    "bath mat", "bookshelf", "wall unit", "piano", "washing machine", "dishwasher",
    "ceiling light", "table", "desk", "dresser", "highboard", "showcase", "locker",
    "screen divider", "ladder",
})

#: Excluded anchors of closest / farthest and between (small, cluttered classes).
EXCLUDED_ANCHORS_HORIZONTAL = frozenset({
    "clothing", "clothes", "cup", "books", "book", "bottle", "towel",
})

#: Excluded anchors of the vertical and support relations.
EXCLUDED_ANCHORS_VERTICAL = frozenset({"cup", "keyboard"})

_OTHER_ROOM = " /other room"
_unknown: Counter[str] = Counter()


def normalize_label(raw_label: str) -> str:
    """Lower case, stripped, inner whitespace collapsed to one space."""
    return " ".join(str(raw_label).lower().split())


@cache
def mapping() -> dict[str, str]:
    """The mapping file as {normalised raw label: category}."""
    path = resources.files("cgb") / "data" / "categories.csv"
    out: dict[str, str] = {}
    with path.open("r", encoding="utf-8", newline="") as f:
        reader = csv.DictReader(f)
        if reader.fieldnames is None or {"raw_label", "category"} - set(reader.fieldnames):
            raise ValueError(f"{path}: expected columns raw_label,category")
        for n, row in enumerate(reader, start=2):
            raw, cat = normalize_label(row["raw_label"] or ""), normalize_label(row["category"] or "")
            if not raw or not cat:
                raise ValueError(f"{path}: line {n}: empty raw_label or category")
            if out.get(raw, cat) != cat:
                raise ValueError(f"{path}: line {n}: {raw!r} mapped twice ({out[raw]!r}, {cat!r})")
            out[raw] = cat
    return out


@cache
def categories() -> frozenset[str]:
    """Every merged category of the mapping (``UNKNOWN`` not included)."""
    return frozenset(mapping().values())


def lookup(raw_label: str) -> str | None:
    """The category of a raw label, or None when the mapping does not know it.

    Tries the normalised label, then without 3RScan's " /other room" suffix,
    then simple singular forms ("-s", "-es").
    """
    m = mapping()
    label = normalize_label(raw_label)
    if label.endswith(_OTHER_ROOM):
        label = label[: -len(_OTHER_ROOM)].strip()
    for cand in (label, label[:-1] if label.endswith("s") else "", label[:-2] if label.endswith("es") else ""):
        if cand and cand in m:
            return m[cand]
    return None


def category_of(raw_label: str) -> str:
    """Merged category of a raw label; ``UNKNOWN`` (and recorded) when unmapped."""
    cat = lookup(raw_label)
    if cat is None:
        _unknown[normalize_label(raw_label)] += 1
        return UNKNOWN
    return cat


def unknown_labels() -> dict[str, int]:
    """Labels ``category_of`` could not map in this process, with their counts."""
    return dict(sorted(_unknown.items()))


def clear_unknown_labels() -> None:
    """Forget the recorded unknown labels."""
    _unknown.clear()


def find_unknown(labels: Iterable[str]) -> list[str]:
    """The distinct normalised labels among ``labels`` that do not map (pure)."""
    return sorted({normalize_label(x) for x in labels if lookup(x) is None})


def referable(category: str) -> bool:
    """True when a category may be named as a target or an anchor."""
    return category not in STRUCTURE and category not in VAGUE
