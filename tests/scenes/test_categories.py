from __future__ import annotations

import csv
from pathlib import Path

import pytest

from cgb.scenes import categories as C
from cgb.scenes.synthetic.rooms import BUILDERS

#: The shared reference table (the paper's merge), read independently of cgb.
_HERE = Path(__file__).resolve()
SHARED = next((p / "shared" / "reference-data" / "3rscan-categories.tsv" for p in _HERE.parents[2:5]
               if (p / "shared" / "reference-data" / "3rscan-categories.tsv").is_file()), None)
PACKAGED = Path(C.__file__).resolve().parents[1] / "data" / C.DEFAULT_TABLE


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(encoding="utf-8", newline="") as f:
        return list(csv.DictReader(f, delimiter="\t"))


def test_packaged_table_is_the_shared_one():
    rows = _rows(PACKAGED)
    assert len(rows) == 528
    assert len({r["category"] for r in rows}) == 225
    if SHARED is not None:  # the project's shared reference data, where present
        assert PACKAGED.read_bytes() == SHARED.read_bytes()
    notice = PACKAGED.with_name("NOTICE.3rscan-categories.md").read_text(encoding="utf-8")
    assert "CC BY-NC 4.0" in notice and "hm123450/ChangingGroundingBenchmark" in notice


def test_every_official_label_maps_to_its_table_category():
    rows = _rows(PACKAGED)
    wrong = [(r["Label"], C.category_of(r["Label"]), r["category"]) for r in rows
             if C.category_of(r["Label"]) != r["category"]]
    assert wrong == []
    assert C.categories() == {r["category"] for r in rows}


@pytest.mark.parametrize("label, category", [
    ("apron", "cloth"), ("barstool", "stool"), ("child chair", "chair"), ("Chairs", "chair"), ("  coffee   TABLE ", "table"), ("barstools", "stool"),
    ("Kitchen Cabinets", "cabinet"), ("nightstands", "table"), ("wall /other room", "wall"),
    ("doors /other room", "door"), ("Trash Cans", "trash bin"), ("pillows", "pillow"),
    ("shelves", "shelf"), ("boxes", "box"), ("couch", "sofa"), ("rug", "carpet"),
])
def test_normalised_labels(label, category):
    assert C.category_of(label) == category


def test_unknown_labels_recorded_and_not_referable():
    C.clear_unknown_labels()
    assert C.category_of("flux capacitor") == C.UNKNOWN
    assert C.category_of("Flux  Capacitor") == C.UNKNOWN
    assert C.category_of("bookcase") == C.UNKNOWN  # a synonym the paper's table lacks
    assert C.unknown_labels() == {"bookcase": 1, "flux capacitor": 2}
    assert C.find_unknown(["chair", "zorb", "Zorb"]) == ["zorb"]
    C.clear_unknown_labels()
    assert C.unknown_labels() == {}
    assert not C.referable(C.UNKNOWN)


def test_synthetic_labels_are_official():
    official = {C.normalize_label(r["Label"]) for r in _rows(PACKAGED)}
    assert set(BUILDERS) <= official, set(BUILDERS) - official


def test_class_lists_are_categories():
    cats = C.categories()
    for name in ("EXTRA_ANCHORS", "LARGE_CATEGORIES", "CAN_SUPPORT", "CANNOT_BE_SUPPORTED",
                 "EXCLUDED_ANCHORS_HORIZONTAL", "EXCLUDED_ANCHORS_VERTICAL"):
        missing = getattr(C, name) - cats
        assert not missing, (name, missing)
    assert len(C.EXTRA_ANCHORS) == 24
    assert C.VAGUE - cats == {C.UNKNOWN}
    assert C.STRUCTURE == {"wall", "floor", "ceiling"}
    assert not C.referable("wall") and not C.referable("object") and C.referable("chair")
    assert {"fireplace", "tv"} <= C.EXTRA_ANCHORS
    # Support rules: surfaces hold things, fixtures are never on anything.
    assert {"table", "shelf", "bed", "cabinet", "counter"} <= C.CAN_SUPPORT
    assert {"door", "window", "bed", "table"} <= C.CANNOT_BE_SUPPORTED
    assert not {"lamp", "book", "cup", "pillow"} & C.CANNOT_BE_SUPPORTED


def test_other_table_of_the_same_shape(tmp_path):
    p = tmp_path / "mine.tsv"
    p.write_text("# my merge\nGlobal ID\tLabel\tcategory\n1\tchair\tseat\n2\tArm Chair\tseat\n3\tlamp\tlight\n",
                 encoding="utf-8")
    t = C.CategoryTable.read(p)
    assert t.category_of("Chairs") == "seat" and t.category_of("arm chairs") == "seat"
    assert t.category_of("table") == C.UNKNOWN and t.unknown == {"table": 1}
    assert t.categories == {"seat", "light"}
    assert t.version.startswith("table sha256:") and t.version != C.CATEGORY_VERSION
    assert C.category_of("table") == "table"  # the default table is untouched


@pytest.mark.parametrize("text, needle", [
    ("Label,category\nchair,seat\n", "missing column"),
    ("Label\tcategory\nchair\t\n", "line 2: column 'category': empty"),
    ("Label\tcategory\nchair\tseat\nChair\tstool\n", "line 3: column 'Label': 'chair' mapped twice"),
    ("Label\tcategory\n", "no rows"),
])
def test_bad_tables_name_line_and_column(tmp_path, text, needle):
    p = tmp_path / "bad.tsv"
    p.write_text(text, encoding="utf-8")
    with pytest.raises(ValueError, match="bad.tsv") as e:
        C.CategoryTable.read(p)
    assert needle in str(e.value)
