"""Oracle text answers, large categories, and the oracle's isolation from scene and benchmark code."""

from __future__ import annotations

import ast
from pathlib import Path

import cgb.perception as perception
from cgb.benchmark.record import RELATIONS, VERIFIABLE
from cgb.perception import query
from cgb.perception.oracle import is_large_category
from cgb.perception.oracle.text import DIRECTION_OF, VERIFIABLE_RELATIONS


def test_large_categories():
    assert is_large_category("beds") and is_large_category("closet")
    assert not is_large_category("cup")


def test_relation_vocabulary_matches_the_benchmark_records():
    # The parser and the records name the same seven relations; verifiable = support / vertical.
    assert set(query.RELATIONS) == set(RELATIONS) == set(DIRECTION_OF)
    assert VERIFIABLE_RELATIONS == {r for r, v in VERIFIABLE.items() if v}


#: What the oracle and the query parser may import from cgb: no scenes (but the label
#: table), no benchmark (relations, descriptions, samples), no renderer, no methods.
ALLOWED_CGB = ("cgb.frame", "cgb.geometry", "cgb.perception", "cgb.scenes.categories",
               "cgb.truth",  # the evaluator's channel for the instance layer of handed frames
               "cgb.lazyframe",  # frames read on demand (imports only cgb.frame and cgb.geometry)
               "cgb.once")  # a cache (imports nothing of cgb)


def _imports(tree: ast.AST) -> list[str]:
    names: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            mod = node.module or ""
            names += [mod] if mod not in ("cgb.scenes", "cgb") else [f"{mod}.{a.name}" for a in node.names]
    return names


def test_oracle_imports_no_benchmark_or_scene_code():
    """The oracle's modules import no benchmark relation / description code, scene, mesh, renderer
    or sample code, and touch no target id."""
    root = Path(perception.__file__).parent
    files = [*sorted((root / "oracle").glob("*.py")), root / "query.py"]
    assert len(files) >= 8
    for path in files:
        source = path.read_text()
        tree = ast.parse(source)
        for name in _imports(tree):
            if name.startswith("cgb"):
                assert name.startswith(ALLOWED_CGB), f"{path.name} imports {name}"
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute):
                assert node.attr not in {"mesh", "objects", "target_id", "anchor_ids", "gt_box", "vertices"}, (
                    f"{path.name} reads .{node.attr}"
                )
        assert "Sample" not in source and "Scan(" not in source, path.name


def test_oracle_reads_the_instance_layer_only_through_require_truth():
    root = Path(perception.__file__).parent / "oracle"
    for path in sorted(root.glob("*.py")):
        tree = ast.parse(path.read_text())
        reads = [n for n in ast.walk(tree) if isinstance(n, ast.Attribute) and n.attr == "truth"]
        assert not reads, f"{path.name} reads .truth directly; use require_truth(frame)"
        channel = "truth_of" in path.read_text()
        assert channel == (path.name == "truth.py"), f"{path.name}: only truth.py reads the channel"
