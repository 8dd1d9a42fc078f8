"""``cgb.eval`` imports form no circle, lazy imports inside functions included."""

from __future__ import annotations

import ast
from pathlib import Path

import cgb.eval

EVAL = Path(cgb.eval.__file__).parent


def _edges() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {}
    for path in EVAL.glob("*.py"):
        name = path.stem
        deps = graph.setdefault(name, set())
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                mods = [node.module]
                if node.module == "cgb.eval":
                    mods = [f"cgb.eval.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            else:
                continue
            for m in mods:
                if m.startswith("cgb.eval."):
                    deps.add(m.split(".")[2])
        deps.discard(name)
    return graph


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> list[str] | None:
        state[n] = 1
        stack.append(n)
        for d in sorted(graph.get(n, ())):
            if state.get(d) == 1:
                return stack[stack.index(d):] + [d]
            if d not in state and (c := visit(d)):
                return c
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state and (c := visit(n)):
            return c
    return None


def test_eval_imports_are_acyclic():
    graph = _edges()
    assert {"types", "worker_cache", "report", "plots", "tasks", "diagnostics"} <= set(graph)
    assert _cycle(graph) is None, " -> ".join(_cycle(graph) or [])


def test_cycle_finder_finds_a_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]


def test_shared_types_sit_below_the_views():
    graph = _edges()
    assert graph["types"] <= {"metrics", "names"} and not graph["names"]
    assert "tasks" not in graph["plots"] | graph["gallery"] | graph["html"]
    assert "report" not in graph["diagnostics"]
