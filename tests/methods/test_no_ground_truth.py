"""Methods never touch ground truth: no ``truth`` attribute, no scene or sample access.

What a method's modules may import is checked for the whole package by ``tests/test_layering.py``
(``METHODS_NEVER``: scenes, renderer, memory files, the truth channel, samples, the evaluator).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import cgb.methods

METHOD_FILES = sorted(Path(cgb.methods.__file__).parent.rglob("*.py"))
FORBIDDEN_IMPORTS = ("cgb.scenes", "cgb.render", "cgb.memory", "cgb.truth", "cgb.benchmark.samples",
                     "cgb.benchmark.build", "cgb.run", "cgb.report")


@pytest.mark.parametrize("path", METHOD_FILES, ids=lambda p: p.name)
def test_method_source_never_reads_truth_or_scenes(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute):
            assert node.attr != "truth", f"{path}:{node.lineno} reads .truth"
        if isinstance(node, ast.Constant) and node.value == "truth":
            raise AssertionError(f"{path}:{node.lineno} names 'truth' (getattr?)")
        if isinstance(node, ast.ImportFrom) and node.module:
            assert not node.module.startswith(FORBIDDEN_IMPORTS), f"{path}:{node.lineno} imports {node.module}"
        if isinstance(node, ast.Import):
            for a in node.names:
                assert not a.name.startswith(FORBIDDEN_IMPORTS), f"{path}:{node.lineno} imports {a.name}"
    assert ".truth" not in path.read_text(), f"{path} mentions .truth"


def test_the_check_can_fail(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("def f(frame):\n    return frame.truth\n")
    with pytest.raises(AssertionError):
        test_method_source_never_reads_truth_or_scenes(bad)
