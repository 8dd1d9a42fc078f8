"""The package's layering: which top-level parts of ``cgb`` may import which, and no import circle.

Every import of a ``cgb`` module counts, at module level, under ``TYPE_CHECKING`` and inside
functions alike: a lazy import is still an arrow. Parts are listed from the ground up; a part may
import only parts of lower floors (and itself), so no arrow runs back up and no two parts lean on
each other. Within a part, modules form no circle either. ``cgb.methods`` has stricter rules of
its own on top (it never reaches what holds ground truth): a method's code must not be able to
import its way to the scene, the renderer, the memory files, the truth channel or the evaluator.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable
from pathlib import Path

import pytest

import cgb

SRC = Path(cgb.__file__).resolve().parent.parent

FLOORS: list[set[str]] = [
    {"geometry", "csvsafe", "once", "limits", "loading", "version"},
    {"frame"},
    {"lazyframe"},
    {"truth"},  # the evaluator's channel for the instance layer: below env and perception alike
    {"scenes"},
    {"perception", "render"},  # neither knows the other
    {"memory"},  # the memory format: below the benchmark that writes it and the env that reads it
    {"benchmark"},
    {"env"},
    {"methods"},
    {"run"},
    {"report"},
    {"api"},
    {"cli"},
    {"__main__"},
]
"""Top-level parts of ``cgb`` (a sub-package or a module), from the ground floor up."""

ROOT = "cgb"
"""The package face (``cgb/__init__.py``): it loads ``cgb.api`` on first use of an API name."""

LAZY = {
    "cgb": "the package face: `import cgb` stays light, the API loads on the first use of an API name",
    "cgb.render": "the package face: `import cgb.render` loads moderngl only when a Renderer is asked for",
    "cgb.scenes": "the package face: importing the scene model does not load the 3RScan reader (load_root does)",
    "cgb.cli.*": "each command imports its machinery when it runs, so `cgb --help` and light commands stay fast",
}
"""The only modules (``pkg.*``: a package and all it holds) that import ``cgb`` modules inside functions, and why."""

METHODS_NEVER = ("cgb.scenes", "cgb.render", "cgb.memory", "cgb.truth", "cgb.benchmark.samples",
                 "cgb.benchmark.build", "cgb.benchmark.scene_loading", "cgb.run", "cgb.report", "cgb.api",
                 "cgb.cli")
"""What no module of ``cgb.methods`` imports: scenes, renderer, memory files, truth, the evaluator."""


def modules(src: Path = SRC) -> dict[str, Path]:
    """``cgb.x.y`` -> its file, for every module and package of the tree under ``src``."""
    out = {}
    for p in sorted((src / ROOT).rglob("*.py")):
        parts = p.relative_to(src).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = p
    return out


def imports(name: str, path: Path, known: Iterable[str], *, lazy: bool = False) -> list[tuple[str, int]]:
    """(imported cgb module, line) of every import in the file; ``from pkg import mod`` names ``pkg.mod``.

    ``lazy``: only the imports made inside functions."""
    known = set(known)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    tree = ast.parse(path.read_text(encoding="utf-8"))
    inside = {id(n) for f in ast.walk(tree) if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef))
              for n in ast.walk(f)}
    out = []
    for node in ast.walk(tree):
        if lazy and id(node) not in inside:
            continue
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(up + ([node.module] if node.module else []))
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
        else:
            continue
        out += [(t, node.lineno) for t in targets if t == ROOT or t.startswith(ROOT + ".")]
    return out


def part(module: str) -> str:
    """The top-level part of a module (``cgb.run.tasks`` -> ``run``; the face itself -> ``cgb``)."""
    return module.split(".")[1] if "." in module else ROOT


def floor_of(p: str, floors: list[set[str]] = FLOORS) -> int:
    for i, names in enumerate(floors):
        if p in names:
            return i
    raise AssertionError(f"cgb.{p} is on no floor of FLOORS: add it to the layering")


def resolve(target: str, known: set[str]) -> str:
    """The module an import names (``cgb.geometry.Box3D`` -> ``cgb.geometry``)."""
    while target not in known and "." in target:
        target = target.rpartition(".")[0]
    return target


def ancestors(module: str) -> list[str]:
    """The packages above a module (``cgb.a.b`` -> ``cgb.a``, ``cgb``)."""
    parts = module.split(".")
    return [".".join(parts[:i]) for i in range(len(parts) - 1, 0, -1)]


def graph(src: Path = SRC) -> dict[str, dict[str, int]]:
    """module -> {module it imports: line of the first such import}.

    Importing ``cgb.a.b`` runs the face ``cgb/a/__init__.py`` first, so the importer also imports
    each package above the target that is not above the importer itself (those already run).
    """
    mods = modules(src)
    g: dict[str, dict[str, int]] = {}
    for name, path in mods.items():
        deps = g.setdefault(name, {})
        own = {name, *ancestors(name)}
        for target, line in imports(name, path, mods):
            t = resolve(target, set(mods))
            for m in (t, *ancestors(t)):
                if m not in own and m in mods:
                    deps.setdefault(m, line)
    return g


def arrows_back_up(g: dict[str, dict[str, int]], floors: list[set[str]] = FLOORS) -> list[str]:
    """Imports from a part to a part of its own floor or a higher one (the face may load anything)."""
    bad = []
    for a, deps in g.items():
        pa = part(a)
        if pa == ROOT:
            continue
        for b, line in deps.items():
            pb = part(b)
            if pb == pa:
                continue
            if pb == ROOT:
                bad.append(f"{a}:{line} imports the package face cgb (import what it needs from its module)")
            elif floor_of(pb, floors) >= floor_of(pa, floors):
                bad.append(f"{a}:{line} imports {b}: cgb.{pb} is not below cgb.{pa}")
    return bad


def circles(g: dict[str, dict[str, int]]) -> list[list[str]]:
    """Strongly connected sets of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in g.get(v, {}):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(g):
        if v not in index:
            visit(v)
    return found


def test_every_part_is_on_a_floor():
    for name in modules():
        floor_of(part(name)) if part(name) != ROOT else None


def test_no_arrow_runs_back_up():
    bad = arrows_back_up(graph())
    assert not bad, "imports against the layering:\n" + "\n".join(bad)


def test_no_import_circle():
    found = circles(graph())
    assert not found, "import circles: " + "; ".join(" <-> ".join(c) for c in found)


def lazy_imports(src: Path = SRC) -> list[str]:
    """``module:line imports target`` for each import of a ``cgb`` module inside a function, outside ``LAZY``."""
    mods = modules(src)
    return [f"{name}:{line} imports {target} inside a function" for name, path in mods.items()
            if not any(name == k or (k.endswith(".*") and (name + ".").startswith(k[:-1])) for k in LAZY)
            for target, line in imports(name, path, mods, lazy=True)]


def test_imports_inside_functions_only_where_they_keep_something_lazy():
    bad = lazy_imports()
    assert not bad, "move these to the top of their module (or say in LAZY why not):\n" + "\n".join(bad)


def test_methods_never_reach_truth_scenes_or_the_evaluator():
    g = graph()
    bad = [f"{a}:{line} imports {b}" for a, deps in g.items() if a.startswith("cgb.methods")
           for b, line in deps.items() if b.startswith(METHODS_NEVER)]
    assert not bad, "\n".join(bad)


def test_the_agents_share_common_code_not_each_other():
    """MCG and CAG both build on ``cgb.methods`` (context, free space, policies, scans); neither imports the other."""
    g = graph()
    for a, b in (("cgb.methods.cag", "cgb.methods.mcg"), ("cgb.methods.mcg", "cgb.methods.cag")):
        bad = [f"{m}:{line} imports {d}" for m, deps in g.items() if m.startswith(a) for d, line in deps.items()
               if d.startswith(b)]
        assert not bad, "\n".join(bad)


def test_the_architecture_doc_draws_these_floors():
    """docs/architecture.md lists the floors top down, parts of one floor separated by ', ' or ' | '."""
    doc = (SRC.parent / "docs" / "architecture.md").read_text(encoding="utf-8")
    block = doc.split("## Floors", 1)[1].split("```", 2)[1]
    drawn = [line.split("  ")[0].replace(" | ", ", ").split(", ") for line in block.strip().splitlines()]
    order = {n: i for i, f in enumerate(FLOORS) for n in f}
    flat = [n for f in drawn[::-1] for n in f]
    assert sorted(flat) == sorted(order), "the doc's floors name other parts than FLOORS"
    levels = [sorted(order[n] for n in f) for f in drawn[::-1]]  # a line may hold adjacent floors
    assert all(a[-1] < b[0] for a, b in zip(levels, levels[1:], strict=False)), f"the doc's floors are out of order: {drawn}"


def test_the_checks_can_fail(tmp_path):
    """A tree with a circle, an arrow back up, a method importing the scenes and a circle through a
    package face (``s/__init__.py`` importing a module that imports a sibling of ``s``) fails each check."""
    pkg = tmp_path / "cgb"
    for sub in ("geometry", "methods", "scenes", "scenes/syn"):
        (pkg / sub).mkdir(parents=True)
        (pkg / sub / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("")
    (pkg / "geometry" / "a.py").write_text("from cgb.geometry import b\n")
    (pkg / "geometry" / "b.py").write_text("def f():\n    from cgb.geometry.a import x\n    from cgb.scenes import c\n")
    (pkg / "scenes" / "c.py").write_text("")
    (pkg / "methods" / "m.py").write_text("from cgb.scenes.c import y\n")
    (pkg / "scenes" / "syn" / "__init__.py").write_text("from cgb.scenes.syn.gen import g\n")
    (pkg / "scenes" / "syn" / "gen.py").write_text("from cgb.scenes.writer import w\n")
    (pkg / "scenes" / "syn" / "real.py").write_text("")
    (pkg / "scenes" / "writer.py").write_text("from cgb.scenes.syn.real import r\n")
    g = graph(tmp_path)
    assert circles(g) == [["cgb.geometry.a", "cgb.geometry.b"],
                          ["cgb.scenes.syn", "cgb.scenes.syn.gen", "cgb.scenes.writer"]]
    assert "cgb.geometry.b:3 imports cgb.scenes.c: cgb.scenes is not below cgb.geometry" in arrows_back_up(g)
    with pytest.raises(AssertionError, match="no floor"):
        arrows_back_up({"cgb.nowhere.x": {"cgb.geometry": 1}})
    assert any(b.startswith(METHODS_NEVER) for b in g["cgb.methods.m"])
    assert lazy_imports(tmp_path) == ["cgb.geometry.b:2 imports cgb.geometry.a inside a function",
                                      "cgb.geometry.b:3 imports cgb.scenes.c inside a function"]
