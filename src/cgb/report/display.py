"""Tables as people read them: split to fit 100 columns, best values marked, a legend under each.

``display(t)`` turns a data table of ``cgb.report.tables`` (the CSV form: one
number per cell) into one or more display tables: Table 1 becomes an
accuracy table and a cost table (each cost cell ``mean per sample (paper
unit)``); a per-group table (relation, coarse type, change status) is
transposed so that groups are rows and methods columns, six methods at a
time. ``print_table`` (Rich, labels escaped), ``to_markdown`` and the HTML
page render them with their legend.
"""

from __future__ import annotations

import sys
import textwrap
from collections.abc import Sequence
from typing import Any

from cgb.report.types import Table

BEST = "*"
"""Suffix of the best value in a column (or a row, in transposed tables)."""
MAX_METHOD_COLUMNS = 6
"""Methods per transposed table; more are stacked into further tables."""

ACC_LEGEND = [
    ("method", "full name (short name as given to `cgb run --method`); [...] = the options, perception or "
               "config that tell rows of one method apart"),
    ("n / failed", "samples scored / of them failed or missing (they count as IoU 0)"),
    ("@0.25, @0.5", "Acc@0.25, Acc@0.5: % of samples whose predicted 3D box has IoU >= 0.25 / 0.5 with the ground truth: "
                          "all samples, uni(que) = the target's class occurs once in the scan, mul(tiple)"),
    (BEST, "best in its column"),
]
COST_LEGEND = [
    ("C_a", "actions: observations made (memory frames are free)"),
    ("C_trans", "translation time, s: horizontal distance moved at 0.5 m/s"),
    ("C_rot", "rotation time, s: rotation angle at 1 rad/s"),
    ("C_m", "motion time, s: C_trans + C_rot"),
    ("mean (paper)", "mean per sample (in brackets the paper's unit, used by its Table 1: the total over "
                     "the samples / 1000, i.e. thousands of actions or of seconds)"),
    (BEST, "lowest in its column"),
]


def _f(v: Any, fmt: str) -> str:
    return "-" if v is None else format(v, fmt)


def _mark_best(rows: list[list[str]], values: list[list[float | None]], *, lowest: bool,
               by_row: bool = False) -> None:
    """Append ``BEST`` to the best cell of each column (or row) of ``values`` (None = no value)."""
    if not rows:
        return
    lines = values if by_row else [list(c) for c in zip(*values, strict=True)]
    for i, line in enumerate(lines):
        known = [v for v in line if v is not None]
        if len(known) < 2:  # nothing to compare with
            continue
        best = min(known) if lowest else max(known)
        for j, v in enumerate(line):
            if v is not None and v == best:
                r, c = (i, j) if by_row else (j, i)
                rows[r][c] += BEST


def _label(r: dict[str, Any], perception: bool) -> str:
    """The method's display name; beside a perception column, without the tag that repeats it."""
    label = r["display"]
    if perception and r.get("perception"):
        p = str(r["perception"])
        for tag in (p, p.split(",")[0].removeprefix("vlm=")):
            if label.endswith(f" [{tag}]"):
                return label[: -len(tag) - 3]
    return label


def _accuracy(t: Table, perception: bool) -> Table:
    rec = t.records()
    groups = [("acc25", "@0.25"), ("acc50", "@0.5")]  # short headers: 11 columns fit in 100
    cols = ["method", *(["perception"] if perception else []), "n", "failed"]
    cols += [f"{name}\n{g}" for _, name in groups for g in ("all", "uni", "mul")]
    rows, values = [], []
    for r in rec:
        v = [r[f"{a}{s}"] for a, _ in groups for s in ("", "_unique", "_multiple")]
        values.append(v)
        rows.append([_label(r, perception), *([r["perception"]] if perception else []), str(r["n"]), str(r["failed"]),
                     *(_f(x, ".1f") for x in v)])
    lead = len(cols) - 6
    cells = [row[lead:] for row in rows]
    _mark_best(cells, values, lowest=False)
    rows = [row[:lead] + c for row, c in zip(rows, cells, strict=True)]
    return Table("accuracy", "Accuracy (%)", cols, rows, legend=list(ACC_LEGEND))


def _cost(t: Table, perception: bool) -> Table:
    rec = t.records()
    names = [("C_a", "C_a", "C_a_k", ".2f"), ("C_trans", "C_trans_s", "C_trans_ks", ".1f"),
             ("C_rot", "C_rot_s", "C_rot_ks", ".1f"), ("C_m", "C_m_s", "C_m_ks", ".1f")]
    cols = ["method", *(["perception"] if perception else [])] + [f"{n}\nmean (paper)" for n, *_ in names]
    rows, values = [], []
    for r in rec:
        values.append([r[m] for _, m, _, _ in names])
        rows.append([f"{_f(r[m], fmt)} ({_f(r[k], '.2f')})" for _, m, k, fmt in names])
    _mark_best(rows, values, lowest=True)
    rows = [[_label(r, perception), *([r["perception"]] if perception else []), *cells]
            for r, cells in zip(rec, rows, strict=True)]
    return Table("cost", "Exploration cost", cols, rows, legend=list(COST_LEGEND))


def _transposed(t: Table) -> list[Table]:
    rec = t.records()
    keys = [c[:-2] for c in t.columns if c.endswith("_n")]
    out = []
    for start in range(0, len(rec), MAX_METHOD_COLUMNS):
        part = rec[start:start + MAX_METHOD_COLUMNS]
        same_n = all(len({r[f"{k}_n"] for r in part if r[f"{k}_n"]}) <= 1 for k in keys)
        cols = [t.columns[0] if t.columns[0] != "method" else "group", *(["n"] if same_n else []),
                *(r["method"] for r in part)]
        cols[0] = {"relations": "relation", "coarse": "coarse type", "change_status": "change"}.get(t.name, "group")
        rows = []
        values = []
        for k in keys:
            ns = [r[f"{k}_n"] for r in part]
            cells = [f"{_f(r[f'{k}@0.25'], '.1f')}/{_f(r[f'{k}@0.5'], '.1f')}"
                     + ("" if same_n or r[f"{k}@0.25"] is None else f" ({r[f'{k}_n']})") for r in part]
            values.append([r[f"{k}@0.25"] for r in part])
            rows.append([k, *([str(max(ns))] if same_n else []), *cells])
        lead = 2 if same_n else 1
        cells = [row[lead:] for row in rows]
        _mark_best(cells, values, lowest=False, by_row=True)
        rows = [row[:lead] + c for row, c in zip(rows, cells, strict=True)]
        legend = [(cols[0], _GROUP_HELP.get(t.name, "")), ("n", "samples in the group"),
                  ("cell", "Acc@0.25 / Acc@0.5 in %" + ("" if same_n else ", (n) samples")),
                  (BEST, "best Acc@0.25 in its row")]
        legend += [(r["method"], r["display"]) for r in part if r["display"] != r["method"]]
        title = t.title + (f" ({start // MAX_METHOD_COLUMNS + 1})" if len(rec) > MAX_METHOD_COLUMNS else "")
        out.append(Table(t.name, title, cols, rows, legend=legend))
    return out


_GROUP_HELP = {
    "relations": "the Sr3D relation of the query",
    "coarse": "horizontal (closest/farthest), vertical (above/below), support (on), between",
    "change_status": "target_* / anchor_*: whether the target / anchors stayed, moved or were added since S_p",
}


def _flipped(t: Table) -> list[Table]:
    """A wide per-method table (module rates, module times) with its columns as rows, methods as columns."""
    rec = t.records()
    skip = {"method", "perception", "display"}
    out = []
    for start in range(0, len(rec), MAX_METHOD_COLUMNS):
        part = rec[start:start + MAX_METHOD_COLUMNS]
        cols = [{"modules": "module", "module_times": "module"}.get(t.name, "row"), *(r["method"] for r in part)]
        rows = [[c, *(t.cell(t.columns.index(c), r[c]) for r in part)] for c in t.columns if c not in skip]
        title = t.title + (f" ({start // MAX_METHOD_COLUMNS + 1})" if len(rec) > MAX_METHOD_COLUMNS else "")
        out.append(Table(t.name, title, cols, rows, legend=list(t.legend)))
    return out


def display(t: Table, *, perception: bool = False) -> list[Table]:
    """The display tables of a data table (see the module docstring); others pass through."""
    if t.name == "table1":
        return [_accuracy(t, perception), _cost(t, perception)]
    if any(c.endswith("_n") for c in t.columns) and "display" in t.columns:
        return _transposed(t)
    if t.columns[:1] == ["method"] and len(t.columns) > 6:
        return _flipped(t)
    return [t]


def compact(t: Table) -> Table:
    """The first display table of ``t`` (kept for callers of the old single-table view)."""
    return display(t)[0]


def legend_lines(t: Table) -> list[str]:
    return [f"{k.replace(chr(10), ' ')}: {v}" for k, v in t.legend]


def to_markdown(t: Table) -> str:
    cols = [c.replace("\n", " ") for c in t.columns]
    head = "| " + " | ".join(cols) + " |"
    sep = "|" + "|".join("---" for _ in cols) + "|"
    body = ["| " + " | ".join(t.cell(i, v).replace("|", "\\|") for i, v in enumerate(r)) + " |" for r in t.rows]
    legend = [f"- {line}" for line in legend_lines(t)]
    return "\n".join([f"### {t.title}", "", head, sep, *body, "", *legend, *([""] if legend else [])])


def print_table(t: Table, console: Any = None) -> None:
    """Rich rendering of a display table with its legend (labels escaped: ``[x=1]`` stays)."""
    from rich import box
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table as RichTable
    from rich.text import Text

    # Piped output (CI logs, `| tee`) gets 100 columns; a terminal its own width.
    console = console or Console(width=None if sys.stdout.isatty() else 100)
    rt = RichTable(title=escape(t.title), title_justify="left", box=box.SIMPLE_HEAD, pad_edge=False,
                   min_width=min(len(t.title) + 2, console.width or 100))
    for i, c in enumerate(t.columns):
        left = c in ("method", "perception", "relation", "coarse type", "change", "group", "row", "module")
        # Text columns wrap between words, not inside them (up to a word of 20 characters).
        word = max((len(w) for r in t.rows for w in t.cell(i, r[i]).split()), default=0) if left else 0
        rt.add_column(escape(c), justify="left" if left else "right", no_wrap=not left and "\n" in c,
                      overflow="fold", min_width=min(word, 20) or None)
    for r in t.rows:
        rt.add_row(*(Text(t.cell(i, v)) for i, v in enumerate(r)))
    console.print(rt)
    width = max(40, (console.width or 100) - 1)
    for line in legend_lines(t):
        console.print(Text(textwrap.fill(line, width, initial_indent="  ", subsequent_indent="    "),
                           style="dim"))


def print_tables(tables: Sequence[Table], console: Any = None, *, perception: bool = False) -> None:
    for t in tables:
        for d in display(t, perception=perception):
            print_table(d, console)
