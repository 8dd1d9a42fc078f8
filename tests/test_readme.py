"""The README's promises: its quick start matches the Makefile, its example method runs."""

from __future__ import annotations

import re
from pathlib import Path

from cgb.methods.factory import make_method
from tests.methods.fakes import FakeEnv, ScriptedVLM, base_script, perception

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_quick_start_is_the_two_make_targets():
    block = README.split("## Quick start", 1)[1].split("```bash", 1)[1].split("```", 1)[0]
    commands = [line.split("#")[0].strip() for line in block.splitlines() if line.split("#")[0].strip()]
    assert commands == ["make demo", "make test"]
    makefile = (ROOT / "Makefile").read_text()
    assert re.search(r"^demo:", makefile, re.M) and re.search(r"^test:", makefile, re.M)
    assert "cgb demo" in makefile or "-m cgb demo" in makefile
    assert "make test" in (ROOT / ".ci" / "run").read_text()


def test_own_method_example_runs(tmp_path):
    code = README.split("# mymethod.py\n", 1)[1].split("```", 1)[0]
    (tmp_path / "mymethod.py").write_text(code)
    assert len(code.strip().splitlines()) <= 30
    method = make_method(f"{tmp_path / 'mymethod.py'}:LookAhead", perception(ScriptedVLM(base_script())), {})
    env = FakeEnv()
    pred = method.run(env)
    assert pred.box is not None
    assert env.cost.actions == 1  # found in the first view


def test_own_method_evaluates_through_the_python_api(tmp_path, monkeypatch):
    """The README's evaluate.py, as written, on a small built benchmark (only its path replaced)."""
    from tests.run.benchfix import make_bench

    code = README.split("# mymethod.py\n", 1)[1].split("```", 1)[0]
    (tmp_path / "mymethod.py").write_text(code)
    script = README.split("# evaluate.py\n", 1)[1].split("```", 1)[0]
    assert 'cgb.load_benchmark("out/demo/bench")' in script
    bench = make_bench(tmp_path / "bench")
    monkeypatch.syspath_prepend(str(tmp_path))
    printed: list[str] = []
    scope = {"print": lambda *a: printed.append(" ".join(map(str, a)))}
    exec(compile(script.replace("out/demo/bench", str(bench)), "evaluate.py", "exec"), scope)
    results = scope["results"]
    assert len(results) == 6 and len(scope["rows"]) == 6
    assert {r["name"] for r in results} == {"lookahead"} and all(r["status"] == "ok" for r in results)
    assert printed and "'n': 6" in printed[0] and "acc25" in printed[0]


def _recipe(makefile: str, target: str) -> str:
    m = re.search(rf"^{re.escape(target)}:[^\n]*\n((?:\t[^\n]*\n)+)", makefile, re.M)
    assert m, target
    return m.group(1)


def test_demo_setup_is_light_and_test_setup_has_the_extras():
    """`make demo` installs the core only; `make test` adds the test extras and the pinned CPU torch."""
    makefile = (ROOT / "Makefile").read_text()
    assert re.search(r"^demo: venv$", makefile, re.M) and re.search(r"^test: venv-test", makefile, re.M)
    core = _recipe(makefile, "$(CORE_STAMP)")
    assert "pip install -q -e .\n" in core and "[" not in core and "torch" not in core
    full = _recipe(makefile, "$(TEST_STAMP)")
    assert "$(TORCH)" in full and '-e ".[$(TEST_EXTRAS)]"' in full
    extras = re.search(r"^TEST_EXTRAS := (.*)$", makefile, re.M).group(1).split(",")
    assert re.search(r"^TORCH := torch==2\.13\.0$", makefile, re.M)
    # A local CPU wheel when pip's find-links has one (offline CI), else PyTorch's CPU index: never CUDA.
    assert re.search(r"^TORCH_CPU_INDEX := https://download\.pytorch\.org/whl/cpu$", makefile, re.M)
    assert "--dry-run --ignore-installed --no-index --no-deps \"$(TORCH)\"" in full
    assert "--extra-index-url $(TORCH_CPU_INDEX)" in full
    import tomllib

    declared = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert set(extras) <= set(declared) and "test" in extras
    core_deps = " ".join(tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"])
    for heavy in ("torch", "transformers", "ray", "openai"):
        assert heavy not in core_deps
