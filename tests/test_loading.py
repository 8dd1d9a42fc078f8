"""``cgb.loading.load_object``: the one loader of ``module:name`` and ``file.py:name`` specs."""

from __future__ import annotations

import pytest

from cgb.loading import LoadError, is_file_spec, load_object, split_spec


def test_modules_and_files(tmp_path):
    assert load_object("cgb.geometry:Box3D").__name__ == "Box3D"
    f = tmp_path / "mine.py"
    f.write_text("VALUE = 1\n")
    assert load_object(f"{f}:VALUE") == 1
    f.write_text("VALUE = 2\n")  # an edited file is imported again
    assert load_object(f"{f}:VALUE") == 2
    assert is_file_spec(f"{f}:VALUE") and not is_file_spec("cgb.geometry:Box3D")
    assert split_spec("C:/x/mine.py:Thing") == ("C:/x/mine.py", "Thing")


@pytest.mark.parametrize("spec, match", [
    ("cgb.geometry", "expected 'module:name'"),
    ("cgb.geometry:", "expected 'module:name'"),
    ("no_such_pkg.mod:X", r"cannot import no_such_pkg.mod \(No module named 'no_such_pkg'\)"),
    ("cgb.geometry:Nope", "cgb.geometry has no 'Nope'"),
    ("/nowhere/x.py:X", "file /nowhere/x.py not found"),
])
def test_errors_say_what_is_missing(spec, match):
    with pytest.raises(LoadError, match=match):
        load_object(spec)


def test_a_file_that_fails_to_import_is_not_kept(tmp_path):
    f = tmp_path / "broken.py"
    f.write_text("import no_such_module_here\n")
    with pytest.raises(LoadError, match="cannot import"):
        load_object(f"{f}:X")
    import sys

    assert not [m for m in sys.modules if m.startswith("cgb_user_method_") and "broken" in str(
        getattr(sys.modules[m], "__file__", ""))]
