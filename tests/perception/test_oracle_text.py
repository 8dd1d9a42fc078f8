"""Oracle text reading (query parsing, category names) and its isolation from scene data."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import cgb.perception as perception
from cgb.perception.oracle import is_large_category, normalize_category, parse_query, same_category


@pytest.mark.parametrize(
    ("query", "target", "anchors", "relation"),
    [
        ("the chair closest to the table", "chair", ["table"], "closest"),
        ("Find the office chair that is farthest from the desk.", "office chair", ["desk"], "farthest"),
        ("the pillow which is lying on the bed", "pillow", ["bed"], "supported_by"),
        ("the cup on top of the kitchen counter", "cup", ["kitchen counter"], "supported_by"),
        ("locate the shelf under and supporting the tv", "shelf", ["tv"], "supporting"),
        ("the lamp over the nightstand", "lamp", ["nightstand"], "above"),
        ("the box beneath the table", "box", ["table"], "below"),
        ("the stool between the sofa and the armchair", "stool", ["sofa", "armchair"], "between"),
        ("the cushion nearest to the couch", "cushion", ["couch"], "closest"),
    ],
)
def test_parse_query(query, target, anchors, relation):
    p = parse_query(query)
    assert p is not None
    assert (p.target, p.anchors, p.relation) == (target, anchors, relation)


@pytest.mark.parametrize("query", ["the red chair", "", "closest to the table", "the chair closest to",
                                   "the lamp between the bed"])
def test_unparseable_queries(query):
    assert parse_query(query) is None


def test_category_names():
    assert same_category("Chairs", "chair")
    assert same_category("couch", "sofa")
    assert not same_category("chair", "table")
    assert not same_category("xyzzy", "plugh")  # unknown names compare by their own text
    assert normalize_category("Wooden Gizmos!") == "wooden gizmo"
    assert is_large_category("beds") and is_large_category("closet")
    assert not is_large_category("cup")


ALLOWED_CGB = ("cgb.frame", "cgb.geometry", "cgb.perception", "cgb.benchmark.record",
               "cgb.benchmark.relations", "cgb.scenes.categories",
               "cgb.env.truth")  # the evaluator's channel for the instance layer of handed frames


def test_oracle_reads_no_scene_data():
    """The oracle's modules import no scene, mesh, renderer or sample code and touch no target id."""
    files = sorted((Path(perception.__file__).parent / "oracle").glob("*.py"))
    assert len(files) >= 5
    for path in files:
        source = path.read_text()
        tree = ast.parse(source)
        for node in ast.walk(tree):
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                mod = node.module or ""
                names = [mod] if mod != "cgb.scenes" else [f"cgb.scenes.{a.name}" for a in node.names]
            for name in names:
                if name.startswith("cgb"):
                    assert name.startswith(ALLOWED_CGB), f"{path.name} imports {name}"
            if isinstance(node, ast.Attribute):
                assert node.attr not in {"mesh", "objects", "target_id", "anchor_ids", "gt_box", "vertices"}, (
                    f"{path.name} reads .{node.attr}"
                )
        assert "Sample" not in source and "Scan(" not in source, path.name
