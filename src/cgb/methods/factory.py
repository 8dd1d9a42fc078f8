"""``make_method``: a method name (or ``module:Class`` / ``path.py:Class``) -> a ``Method``.

Built-in names map to ``"module:Class"`` strings imported on use, so adding a
method is one line here and a missing optional dependency only bites the
method that needs it. Methods are constructed as ``Class(perception, **options)``.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
from pathlib import Path
from typing import Any

from cgb.methods.base import Method
from cgb.perception.base import Perception

#: Built-in method names -> "module:Class".
METHODS: dict[str, str] = {
    "lookaround": "cgb.methods.reference:LookAroundLargest",
    "noop": "cgb.methods.reference:NoOp",
    "wg": "cgb.methods.baselines:WanderingGrounding",
    "crg": "cgb.methods.baselines:CentralRotationGrounding",
    "mog": "cgb.methods.baselines:MemoryOnlyGrounding",
    "crop3d": "cgb.methods.crop3d:MemoryCropped3DGrounding",
    "mcg": "cgb.methods.mcg.agent:MemChangingGrounder",
    "cag": "cgb.methods.cag.agent:ChangeAwareGrounder",
}


class MethodError(ValueError):
    """An unknown method name, an unloadable class or bad method options."""


def method_names() -> list[str]:
    return sorted(METHODS)


def resolve_method_class(name: str) -> type:
    """The class for a built-in name, ``package.module:Class`` or ``path/to/file.py:Class``."""
    spec = METHODS.get(name, name)
    if ":" not in spec:
        raise MethodError(
            f"unknown method {name!r}; built-in methods: {', '.join(method_names())} "
            "(or give 'package.module:Class' or 'path/to/file.py:Class')"
        )
    module_name, _, class_name = spec.rpartition(":")
    try:
        if module_name.endswith(".py"):
            path = Path(module_name)
            if not path.is_file():
                raise MethodError(f"method {name!r}: file {path} not found")
            # Keyed by the file's content too: a file edited since it was imported is imported again.
            key = hashlib.sha256(str(path.resolve()).encode() + b"\0" + path.read_bytes()).hexdigest()[:16]
            mod_id = f"cgb_user_method_{key}"
            if mod_id in sys.modules:
                module = sys.modules[mod_id]
            else:
                spec_ = importlib.util.spec_from_file_location(mod_id, path)
                assert spec_ is not None and spec_.loader is not None
                module = importlib.util.module_from_spec(spec_)
                sys.modules[mod_id] = module
                spec_.loader.exec_module(module)
        else:
            module = importlib.import_module(module_name)
    except ImportError as e:
        raise MethodError(f"method {name!r}: cannot import {module_name} ({e})") from e
    cls = getattr(module, class_name, None)
    if cls is None:
        raise MethodError(f"method {name!r}: {module_name} has no class {class_name!r}")
    return cls


def make_method(name: str, perception: Perception, options: dict[str, Any] | None = None) -> Method:
    """Construct method ``name`` with ``perception`` and keyword ``options``."""
    cls = resolve_method_class(name)
    try:
        method = cls(perception, **(options or {}))
    except TypeError as e:
        raise MethodError(f"method {name!r}: bad options {sorted(options or {})}: {e}") from e
    if not isinstance(method, Method):
        raise MethodError(f"method {name!r}: {cls.__name__} lacks 'name' or 'run(env)'")
    return method
