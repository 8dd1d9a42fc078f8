"""``load_object("module:name")``: the one loader of objects named by a spec string.

A spec is ``package.module:name`` (imported with ``importlib``) or
``path/to/file.py:name`` (a file outside any package: a user's method). A file
is imported under a name keyed by its path and content, so a file edited since
it was imported is imported again (and two files of one name do not clash).
``split_spec`` tells the two halves apart without importing anything. Every
failure is a ``LoadError`` saying what could not be found; callers put their
own subject in front (``method 'x': ...``).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
from pathlib import Path
from types import ModuleType
from typing import Any


class LoadError(ValueError):
    """A spec that names nothing loadable (the message says which part is missing)."""


def split_spec(spec: str) -> tuple[str, str]:
    """(module or file, name) of ``module:name``; ``LoadError`` without both halves.

    Split at the last colon, so a Windows-style or URL-like module part keeps its own colons.
    """
    module, sep, name = str(spec).rpartition(":")
    if not sep or not module.strip() or not name.strip():
        raise LoadError(f"expected 'module:name' or 'path/to/file.py:name', got {spec!r}")
    return module.strip(), name.strip()


def is_file_spec(spec: str) -> bool:
    """Whether ``spec`` names a ``file.py:name`` (not an importable module)."""
    module, sep, _ = str(spec).rpartition(":")
    return bool(sep) and module.endswith(".py")


def _file_module(path: Path) -> ModuleType:
    if not path.is_file():
        raise LoadError(f"file {path} not found")
    # Keyed by the file's content too: a file edited since it was imported is imported again.
    key = hashlib.sha256(str(path.resolve()).encode() + b"\0" + path.read_bytes()).hexdigest()[:16]
    mod_id = f"cgb_user_method_{key}"
    if mod_id in sys.modules:
        return sys.modules[mod_id]
    spec = importlib.util.spec_from_file_location(mod_id, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[mod_id] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[mod_id]
        raise
    return module


def load_object(spec: str) -> Any:
    """The object ``spec`` names (``package.module:name`` or ``path/to/file.py:name``).

    ``LoadError`` when the spec is malformed, the file is missing, the module cannot be
    imported (the import's own error is named) or has no such attribute.
    """
    module_name, name = split_spec(spec)
    try:
        module = _file_module(Path(module_name)) if module_name.endswith(".py") else \
            importlib.import_module(module_name)
    except ImportError as e:
        raise LoadError(f"cannot import {module_name} ({e})") from e
    try:
        return getattr(module, name)
    except AttributeError:
        raise LoadError(f"{module_name} has no {name!r}") from None
