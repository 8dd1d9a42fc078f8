"""Changing scenes: the scene model, the 3RScan reader/writer and synthetic rooms."""

from __future__ import annotations

from pathlib import Path

from cgb.scenes.model import (
    STRUCTURE_LABELS,
    ChangeStatus,
    Mesh,
    ObjectInstance,
    Scan,
    SceneHistory,
)


def load_root(
    path: str | Path, *, skip_bad: bool = False, report: list | None = None
) -> list[SceneHistory]:
    """Read every scene of a root in 3RScan layout (real or synthetic).

    With ``skip_bad`` a scan that fails to read is reported (a warning, and
    its ``DatasetError`` appended to ``report`` when given) and left out
    instead of raising.
    """
    from cgb.scenes.rscan.reader import load_root as _load_root

    return _load_root(path, skip_bad=skip_bad, report=report)


__all__ = [
    "STRUCTURE_LABELS",
    "ChangeStatus",
    "Mesh",
    "ObjectInstance",
    "Scan",
    "SceneHistory",
    "load_root",
]
