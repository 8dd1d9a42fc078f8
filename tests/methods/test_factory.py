from __future__ import annotations

import pytest

from cgb.methods.factory import (
    METHODS,
    MethodError,
    make_method,
    method_names,
    resolve_method_class,
)
from cgb.methods.reference import LookAroundLargest, NoOp


class _P:
    name = "p"


def test_builtin_names_resolve():
    assert "lookaround" in method_names()
    m = make_method("lookaround", _P(), {"views": 4})
    assert isinstance(m, LookAroundLargest) and m.config.views == 4
    for name in METHODS:  # every registered entry imports
        assert resolve_method_class(name) is not None


def test_module_and_file_specs(tmp_path):
    assert isinstance(make_method("cgb.methods.reference:NoOp", _P(), {}), NoOp)
    f = tmp_path / "mine.py"
    f.write_text(
        "from cgb.methods.base import Prediction\n"
        "class Mine:\n"
        "    name = 'mine'\n"
        "    def __init__(self, perception, k=1):\n"
        "        self.k = k\n"
        "    def run(self, env):\n"
        "        return Prediction(None)\n"
    )
    m = make_method(f"{f}:Mine", _P(), {"k": 3})
    assert m.name == "mine" and m.k == 3


def test_errors():
    with pytest.raises(MethodError, match="lookaround"):
        make_method("nosuch", _P(), {})
    with pytest.raises(MethodError, match="cannot import"):
        make_method("nosuch_pkg.mod:X", _P(), {})
    with pytest.raises(MethodError, match="has no .Nope."):
        make_method("cgb.methods.reference:Nope", _P(), {})
    with pytest.raises(MethodError, match="bad options"):
        make_method("noop", _P(), {"x": 1})
    with pytest.raises(MethodError, match="not found"):
        make_method("/nonexistent/file.py:X", _P(), {})


def test_lookaround_options_are_typed():
    m = make_method("lookaround", _P(), {"views": "6", "step_deg": 30})
    assert m.config.views == 6 and m.config.step_deg == 30.0
    with pytest.raises(MethodError, match="expected int"):
        make_method("lookaround", _P(), {"views": "many"})
    with pytest.raises(MethodError, match="unknown option"):
        make_method("lookaround", _P(), {"vews": 3})
