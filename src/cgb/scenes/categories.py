"""Object categories: raw 3RScan (and synthetic) labels -> the paper's 225 categories.

The merge is the ChangingGrounding authors' own table,
``cgb/data/3rscan-categories.tsv`` (CC BY-NC 4.0, see
``cgb/data/NOTICE.3rscan-categories.md``): the 528 official 3RScan labels
(column ``Label``) and the category each one merges into (column
``category``). Every official label maps exactly to its table category.

A label outside the table is normalised (case and spacing, 3RScan's
" /other room" suffix, a plural last word) and looked up again; if still
unknown it maps to ``UNKNOWN`` and is recorded, so that ``cgb inspect`` and
``cgb build`` can report it. ``UNKNOWN`` objects are never targets or
anchors. ``cgb build --categories PATH`` reads another table of the same
shape (``CategoryTable.read``).

The class sets below are the ReferIt3D/Sr3D rules the description generator
applies, written for the 225 categories (tests check each name is one).
"""

from __future__ import annotations

import csv
import hashlib
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from functools import cache
from importlib import resources
from pathlib import Path

from cgb.scenes.model import STRUCTURE_LABELS

#: Version of the default table and the class lists; goes into benchmark manifests.
CATEGORY_VERSION = "cgb-categories-2 (ChangingGrounding 528->225)"

#: Category of a label the table does not know.
UNKNOWN = "unknown"

#: File name of the default table inside the ``cgb`` package's ``data/`` folder.
DEFAULT_TABLE = "3rscan-categories.tsv"

#: Columns a category table must have (tab-separated, header on the first line).
LABEL_COLUMN, CATEGORY_COLUMN = "Label", "category"

#: Room structure: never a target or an anchor.
STRUCTURE = frozenset(STRUCTURE_LABELS)

#: Categories too vague to name in a description (besides ``UNKNOWN``).
VAGUE = frozenset({"object", "clutter", "furniture", "pile", UNKNOWN})

#: Large or frequent classes that serve as anchors even when they are not
#: target classes (the paper's "about 24 others"): Sr3D's extra anchors in
#: the 225 categories, plus beds, sofas, wardrobes, doors, windows, sideboards.
EXTRA_ANCHORS = frozenset({
    "bathtub", "board", "blinds", "closet", "clothes dryer", "counter", "fireplace", "ladder",
    "piano", "rack", "refrigerator", "screen", "shower", "stair", "stove", "tv", "tv stand",
    "washing machine", "bed", "sofa", "wardrobe", "door", "window", "sideboard",
})

#: Physically large classes (furniture, fixtures, appliances): an object of
#: these may exceed a view or a small box limit.
LARGE_CATEGORIES = frozenset({
    "bed", "sofa", "sidecouch", "armchair", "sofa chair", "wardrobe", "closet", "cabinet",
    "cupboard", "commode", "sideboard", "shelf", "bookshelf", "showcase", "table", "dining table",
    "office table", "couch table", "counter", "refrigerator", "bathtub", "shower", "piano",
    "fireplace", "radiator", "heater", "door", "window", "curtain", "blinds", "tv stand",
    "washing machine", "clothes dryer", "dish washer", "stove", "oven", "mattress", "bench",
    "stair", "ladder", "boiler", "elevator", "foosball table", "balcony", "board", "tv",
})

#: Classes with a top surface other objects rest on (anchors of ``supported_by``,
#: targets of ``supporting``); Sr3D's list in these categories, plus window
#: (3RScan merges windowsills into it) and fireplace (its mantel).
CAN_SUPPORT = frozenset({
    "table", "dining table", "office table", "couch table", "sidetable", "foosball table",
    "sofa", "sidecouch", "armchair", "sofa chair", "stool", "footstool", "ottoman", "bench",
    "bed", "mattress", "pillow", "cabinet", "cupboard", "commode", "sideboard", "closet",
    "wardrobe", "shelf", "bookshelf", "showcase", "tv stand", "stand", "rack", "counter",
    "box", "crate", "storage", "shoe box", "suitcase", "luggage", "basket", "laundry basket",
    "cart", "microwave", "oven", "stove", "washing machine", "clothes dryer", "dish washer",
    "piano", "toilet", "soap dish", "stair", "rail", "window", "fireplace", "furniture",
    "platform", "organizer", "barrel", "ironing board", "tray", "plate", "dish dryer",
})

#: Classes that stand on the floor or are fixed to the building, so never
#: "on" another object (targets of ``supported_by``, anchors of ``supporting``).
CANNOT_BE_SUPPORTED = frozenset({
    "table", "dining table", "office table", "couch table", "sidetable", "foosball table",
    "sofa", "sidecouch", "chair", "office chair", "rocking chair", "armchair", "sofa chair",
    "stool", "bench", "seat", "cabinet", "cupboard", "commode", "sideboard", "closet",
    "wardrobe", "shelf", "tv stand", "bed", "mattress", "door", "window", "radiator", "heater",
    "curtain", "blinds", "picture", "mirror", "clock", "board", "toilet", "bathtub", "shower",
    "refrigerator", "stove", "oven", "fireplace", "piano", "dish washer", "counter", "stair",
    "rail", "pipe", "column", "pillar", "fan", "basket", "trash bin", "trash can", "bin", "cart",
    "elevator", "boiler", "water heater", "balcony", "roof", "fence", "carpet", "floor mat",
    "ceiling light",
})

#: Excluded anchors of closest / farthest and between (small, cluttered classes).
EXCLUDED_ANCHORS_HORIZONTAL = frozenset({"cloth", "cup", "book", "bottle", "towel"})

#: Excluded anchors of the vertical and support relations.
EXCLUDED_ANCHORS_VERTICAL = frozenset({"cup", "keyboard"})

_OTHER_ROOM = "/other room"


def normalize_label(raw_label: str) -> str:
    """Lower case, stripped, inner whitespace collapsed to one space."""
    return " ".join(str(raw_label).lower().split())


def _singular(word: str) -> list[str]:
    """Singular candidates of an English plural (most likely first)."""
    out = []
    if word.endswith("ies") and len(word) > 4:
        out.append(word[:-3] + "y")
    if word.endswith("ves") and len(word) > 4:
        out += [word[:-3] + "f", word[:-3] + "fe"]
    if word.endswith("es") and len(word) > 3:
        out.append(word[:-2])
    if word.endswith("s") and not word.endswith("ss") and len(word) > 2:
        out.append(word[:-1])
    return out


def label_variants(raw_label: str) -> list[str]:
    """The normalised label, then without " /other room", then with a singular last word."""
    label = normalize_label(raw_label)
    forms = [label]
    if label.endswith(_OTHER_ROOM):
        forms.append(label[: -len(_OTHER_ROOM)].strip())
    out: list[str] = []
    for f in forms:
        out.append(f)
        head, _, last = f.rpartition(" ")
        out += [f"{head} {s}".strip() for s in _singular(last)]
    return [x for x in dict.fromkeys(out) if x]


@dataclass
class CategoryTable:
    """A label -> category table (the paper's by default)."""

    mapping: dict[str, str]
    """{normalised raw label: category}."""
    source: str
    """Where the table came from (file path or package resource)."""
    version: str
    """Goes into benchmark manifests: ``CATEGORY_VERSION`` or the file's hash."""
    unknown: Counter = field(default_factory=Counter, repr=False)
    """Labels ``category_of`` could not map, with counts (this table, this process)."""

    @classmethod
    def parse(cls, lines: Iterable[str], source: str, version: str | None = None) -> CategoryTable:
        """Parse tab-separated text with ``Label`` and ``category`` columns.

        Lines starting with ``#`` are comments. A bad table raises ``ValueError``
        naming the source, the line and the column.
        """
        text = [ln for ln in lines if not ln.lstrip().startswith("#")]
        reader = csv.DictReader(text, delimiter="\t")
        cols = set(reader.fieldnames or ())
        missing = [c for c in (LABEL_COLUMN, CATEGORY_COLUMN) if c not in cols]
        if missing:
            raise ValueError(f"{source}: not a category table: missing column(s) {missing} "
                             f"(need tab-separated columns {LABEL_COLUMN!r} and {CATEGORY_COLUMN!r})")
        out: dict[str, str] = {}
        for n, row in enumerate(reader, start=2):
            raw = normalize_label(row.get(LABEL_COLUMN) or "")
            cat = normalize_label(row.get(CATEGORY_COLUMN) or "")
            if not raw or not cat:
                col = LABEL_COLUMN if not raw else CATEGORY_COLUMN
                raise ValueError(f"{source}: line {n}: column {col!r}: empty")
            if out.get(raw, cat) != cat:
                raise ValueError(f"{source}: line {n}: column {LABEL_COLUMN!r}: {raw!r} mapped twice "
                                 f"({out[raw]!r}, {cat!r})")
            out[raw] = cat
        if not out:
            raise ValueError(f"{source}: category table has no rows")
        digest = hashlib.sha256("".join(f"{k}\t{v}\n" for k, v in sorted(out.items())).encode()).hexdigest()
        return cls(out, source, version or f"table sha256:{digest[:16]}")

    @classmethod
    def read(cls, path: str | Path) -> CategoryTable:
        """Read a table file (UTF-8, tab-separated; see ``parse``)."""
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as e:
            raise ValueError(f"{path}: cannot read category table ({e})") from None
        return cls.parse(text.splitlines(keepends=True), str(path))

    @property
    def categories(self) -> frozenset[str]:
        """Every category of the table (``UNKNOWN`` not included)."""
        return frozenset(self.mapping.values())

    def lookup(self, raw_label: str) -> str | None:
        """The category of a raw label, or None when the table does not know it."""
        for cand in label_variants(raw_label):
            if cand in self.mapping:
                return self.mapping[cand]
        return None

    def category_of(self, raw_label: str) -> str:
        """Category of a raw label; ``UNKNOWN`` (and recorded) when unmapped."""
        cat = self.lookup(raw_label)
        if cat is None:
            self.unknown[normalize_label(raw_label)] += 1
            return UNKNOWN
        return cat


@cache
def default_table() -> CategoryTable:
    """The paper's table shipped with ``cgb``."""
    res = resources.files("cgb") / "data" / DEFAULT_TABLE
    with res.open("r", encoding="utf-8") as f:
        return CategoryTable.parse(f.readlines(), f"cgb/data/{DEFAULT_TABLE}", CATEGORY_VERSION)


def mapping() -> dict[str, str]:
    """The default table as {normalised raw label: category}."""
    return default_table().mapping


def categories() -> frozenset[str]:
    """Every category of the default table."""
    return default_table().categories


def lookup(raw_label: str) -> str | None:
    """``CategoryTable.lookup`` of the default table."""
    return default_table().lookup(raw_label)


def category_of(raw_label: str) -> str:
    """``CategoryTable.category_of`` of the default table."""
    return default_table().category_of(raw_label)


def unknown_labels() -> dict[str, int]:
    """Labels the default table could not map in this process, with their counts."""
    return dict(sorted(default_table().unknown.items()))


def clear_unknown_labels() -> None:
    """Forget the recorded unknown labels."""
    default_table().unknown.clear()


def find_unknown(labels: Iterable[str], table: CategoryTable | None = None) -> list[str]:
    """The distinct normalised labels among ``labels`` that do not map (pure)."""
    t = table or default_table()
    return sorted({normalize_label(x) for x in labels if t.lookup(x) is None})


def referable(category: str) -> bool:
    """True when a category may be named as a target or an anchor."""
    return category not in STRUCTURE and category not in VAGUE


def recategorize(scenes: Iterable, table: CategoryTable) -> None:
    """Set every object's ``category`` from its raw label with ``table`` (in place).

    ``scenes`` holds ``SceneHistory`` objects read with the default table;
    ``cgb build --categories`` applies its own table this way.
    """
    for scene in scenes:
        for scan in scene.scans:
            for o in scan.objects.values():
                o.category = table.category_of(o.label)
