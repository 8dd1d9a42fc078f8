"""The data types reports, plots and the HTML page share: a run folder, one group's summary, a table.

They sit below every view module (``report``, ``plots``, ``html``, ``diagnostics``)
so that none of those has to import another to name them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cgb.report.metrics import Summary
from cgb.run.names import full_label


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
    """Short display name: the method's name, plus what tells it apart from other groups with its name."""
    name: str = ""
    """The method's own ``name`` (a user's method too), e.g. ``mcg``."""
    title: str = ""
    """The method's full name, e.g. ``Mem-ChangingGrounder`` (the name itself when it has none)."""
    tags: list[str] = field(default_factory=list)
    """What tells this group apart from others of the same method (options, perception, hash)."""

    def __post_init__(self) -> None:
        self.name = self.name or self.method
        self.title = self.title or self.name
        self.label = self.label or self.name

    @property
    def display(self) -> str:
        """``Mem-ChangingGrounder (mcg) [use_memory=False]``."""
        return full_label(self.title, self.name, self.tags)


@dataclass
class Table:
    """A titled table of raw values; ``formats`` maps a column to a format spec for display."""

    name: str
    title: str
    columns: list[str]
    rows: list[list[Any]]
    formats: dict[str, str] = field(default_factory=dict)
    legend: list[tuple[str, str]] = field(default_factory=list)
    """(column, what it means and its unit), shown under the table."""

    def cell(self, col: int, value: Any) -> str:
        if value is None:
            return "-"
        fmt = self.formats.get(self.columns[col])
        return format(value, fmt) if fmt and isinstance(value, (int, float)) else str(value)

    def records(self) -> list[dict[str, Any]]:
        return [dict(zip(self.columns, r, strict=True)) for r in self.rows]
