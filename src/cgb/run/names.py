"""Display names of methods: ``Mem-ChangingGrounder (mcg)``, and a user's method by its own ``name``.

A run records the method's ``name`` and, when the class has one, its
``title`` in ``config.json`` (``method_name``, ``method_title``); the
built-in short names have titles here. Reports show ``title (name)`` in
tables whose rows are methods and the short ``name`` where space is tight,
with the titles spelled out in the legend.
"""

from __future__ import annotations

from typing import Any

TITLES: dict[str, str] = {
    "mcg": "Mem-ChangingGrounder",
    "wg": "Wandering Grounding",
    "crg": "Central Rotation Grounding",
    "mog": "Memory-Only Grounding",
    "cag": "Change-Aware Grounder",
    "crop3d": "Memory-Cropped 3D Grounding",
    "lookaround": "Look-Around (reference)",
    "noop": "No-Op (reference)",
}
"""Full names of the built-in methods (``cgb run --method NAME``)."""


def method_name(spec: str, config: dict[str, Any] | None = None) -> str:
    """The short name of a run's method: its recorded ``name``, else the spec's class or built-in name."""
    config = config or {}
    if config.get("method") == spec and config.get("method_name"):
        return str(config["method_name"])
    if ":" in spec:
        return spec.rpartition(":")[2]
    return spec


def method_title(name: str, spec: str = "", config: dict[str, Any] | None = None) -> str:
    """The full name: recorded ``title``, else the built-in title, else the name itself."""
    config = config or {}
    if config.get("method") == spec and config.get("method_title"):
        return str(config["method_title"])
    base = name.split("[", 1)[0].strip()
    return TITLES.get(spec, TITLES.get(base, name))


def full_label(title: str, name: str, tags: list[str]) -> str:
    """``Mem-ChangingGrounder (mcg) [use_memory=False]``; just the name when it has no other title."""
    head = name if title == name else f"{title} ({name})"
    return head + "".join(f" [{t}]" for t in tags)


def short_label(name: str, tags: list[str]) -> str:
    """``mcg [use_memory=False]``."""
    return name + "".join(f" [{t}]" for t in tags)
