"""``make_method``: a method name (or ``module:Class`` / ``path.py:Class``) -> a ``Method``.

Built-in names map to ``"module:Class"`` strings imported on use, so adding a
method is one line here and a missing optional dependency only bites the
method that needs it. Methods are constructed as ``Class(perception, **options)``.
"""

from __future__ import annotations

from typing import Any

from cgb.loading import LoadError, load_object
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
    try:
        return load_object(spec)
    except LoadError as e:
        raise MethodError(f"method {name!r}: {e}") from e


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
