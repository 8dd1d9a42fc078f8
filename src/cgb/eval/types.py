"""The data types reports, plots and the HTML page share: a run folder, one group's summary, a table.

They sit below every view module (``report``, ``plots``, ``html``, ``diagnostics``)
so that none of those has to import another to name them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cgb.eval.metrics import Summary


@dataclass
class RunData:
    """One run folder: its resolved config and its rows."""

    path: Path
    config: dict[str, Any]
    rows: list[dict[str, Any]]


@dataclass
class RunSummary:
    """Metrics of one (method, perception, config hash) group of a run."""

    method: str
    perception: str
    config_hash: str
    run: Path
    summary: Summary
    rows: list[dict[str, Any]] = field(default_factory=list, repr=False)

    label: str = ""
    """Display name: the method, plus what tells it apart from other groups with its name."""

    def __post_init__(self) -> None:
        self.label = self.label or self.method


@dataclass
class Table:
    """A titled table of raw values; ``formats`` maps a column to a format spec for display."""

    name: str
    title: str
    columns: list[str]
    rows: list[list[Any]]
    formats: dict[str, str] = field(default_factory=dict)

    def cell(self, col: int, value: Any) -> str:
        if value is None:
            return "-"
        fmt = self.formats.get(self.columns[col])
        return format(value, fmt) if fmt and isinstance(value, (int, float)) else str(value)

    def records(self) -> list[dict[str, Any]]:
        return [dict(zip(self.columns, r, strict=True)) for r in self.rows]
