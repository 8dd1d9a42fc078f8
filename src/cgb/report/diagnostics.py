"""Module diagnostics: the paper's module success table from the module outcomes of many episodes.

Each episode's outcomes (True, False, or None for a module that did not run)
are measured when it ends (``cgb.run.measures.diagnose``, where the modules
are defined) and stored in its row's ``modules``. Rates (``module_table``)
follow the paper's chain, in which each stage is counted on the episodes that
reached it with every earlier stage right: MRGS = VP then VCI, MS = OD then
SRI then MP (so MRGS = VP x VCI and MS = OD x SRI x MP, and Total = MRGS x MS);
QAS and QCS count every episode where they ran. ``benchmarks/oracle_rates.py``
and ``cgb report --modules`` both use ``module_table``.
"""

from __future__ import annotations

import math
from typing import Any

from cgb.report.types import Table
from cgb.run.measures import MODULES

__all__ = ["ABBREVIATIONS", "CHAIN", "MODULES", "PAPER_RATES", "TABLE_ORDER", "format_rate", "module_success_table",
           "module_table", "module_time_table", "wilson"]

#: The paper's abbreviations.
ABBREVIATIONS = {
    "query_analysis": "QAS", "classification": "QCS", "view_preselection": "VP", "image_choice": "VCI",
    "detection": "OD", "box_choice": "SRI", "projection": "MP", "mrgs": "MRGS", "ms": "MS", "total": "Total",
}
#: The chain: each module counted on the episodes where every earlier one succeeded.
CHAIN = ("view_preselection", "image_choice", "detection", "box_choice", "projection")
#: The paper's module table (MCG, GPT-4.1, 50 samples), percent.
PAPER_RATES = {
    "total": 36, "query_analysis": 100, "classification": 100, "mrgs": 56, "ms": 64,
    "view_preselection": 70, "image_choice": 80, "detection": 89, "box_choice": 96, "projection": 75,
}
#: Column order of the module table (the paper's).
TABLE_ORDER = ("total", "query_analysis", "classification", "mrgs", "ms", "view_preselection", "image_choice",
               "detection", "box_choice", "projection")



def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95% Wilson score interval of a rate k/n, in percent ((nan, nan) for n = 0)."""
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (100 * max(0.0, mid - half), 100 * min(1.0, mid + half))


def _rate(k: int, n: int) -> dict[str, Any]:
    lo, hi = wilson(k, n)
    return {"runs": n, "successes": k, "rate": 100.0 * k / n if n else math.nan, "low": lo, "high": hi}


def module_table(rows: list[dict[str, bool | None]]) -> dict[str, dict[str, Any]]:
    """Per module: runs, successes, rate and 95% interval (percent), the paper's way.

    QAS and QCS count every episode where they ran. The chain VP -> VCI -> OD
    -> SRI -> MP counts each module on the episodes where it ran and every
    earlier chain module succeeded. MRGS = VP and VCI right (over episodes
    with VP scored); MS = OD, SRI and MP right (over episodes with MRGS
    right); Total = both.
    """
    rows = [r for r in rows if isinstance(r, dict)]
    table: dict[str, dict[str, Any]] = {}
    for m in ("query_analysis", "classification"):
        vals = [bool(r[m]) for r in rows if r.get(m) is not None]
        table[m] = _rate(sum(vals), len(vals))
    reached = [r for r in rows if r.get(CHAIN[0]) is not None]
    for m in CHAIN:
        ran = [r for r in reached if r.get(m) is not None]
        table[m] = _rate(sum(bool(r[m]) for r in ran), len(ran))
        reached = [r for r in ran if r[m]]
    scored = [r for r in rows if r.get(CHAIN[0]) is not None]
    mrgs = [bool(r.get("view_preselection")) and bool(r.get("image_choice")) for r in scored]
    table["mrgs"] = _rate(sum(mrgs), len(mrgs))
    after = [r for r, ok in zip(scored, mrgs, strict=True) if ok]
    ms = [all(bool(r.get(m)) for m in CHAIN[2:]) for r in after]
    table["ms"] = _rate(sum(ms), len(ms))
    table["total"] = _rate(sum(ms), len(scored))
    return table


def format_rate(cell: dict[str, Any], intervals: bool = False) -> str | None:
    """``"80 (41)"`` or, with ``intervals``, ``"80 [66-89] (41)"``; None when the module never ran."""
    if not cell["runs"]:
        return None
    text = f"{cell['rate']:.0f}"
    if intervals:
        text += f" [{cell['low']:.0f}-{cell['high']:.0f}]"
    return f"{text} ({cell['runs']})"


def module_success_table(items: Any, intervals: bool = True) -> Any:
    """The paper's module success table: per method, each module's rate (%), 95% interval and runs."""
    cols = ["method", "perception", *(ABBREVIATIONS[m] for m in TABLE_ORDER)]
    rows = []
    for it in items:
        diag = [r.get("modules") for r in it.rows if isinstance(r.get("modules"), dict)]
        t = module_table(diag)
        rows.append([it.label, it.perception, *(format_rate(t[m], intervals) for m in TABLE_ORDER)])
    rows.append(["paper (MCG, GPT-4.1)", "", *(str(PAPER_RATES[m]) for m in TABLE_ORDER)])
    title = ("Module success rate, % [95% interval] (episodes counted): QAS, QCS over all episodes; "
             "VP, VCI, OD, SRI, MP each over the episodes where every earlier stage was right")
    return Table("modules", title, cols, rows)


def module_time_table(items: Any, top: int = 12) -> Any:
    """Mean wall seconds per sample spent in each traced module (the most expensive ``top``)."""
    per_method = []
    names: dict[str, float] = {}
    for it in items:
        sums: dict[str, float] = {}
        n = 0
        for r in it.rows:
            tr = r.get("trace")
            if not isinstance(tr, dict):
                continue
            n += 1
            for k, v in (tr.get("timings") or {}).items():
                sums[k] = sums.get(k, 0.0) + float(v)
        means = {k: v / n for k, v in sums.items()} if n else {}
        for k, v in means.items():
            names[k] = max(names.get(k, 0.0), v)
        per_method.append((it, means, n))
    keep = sorted(names, key=lambda k: -names[k])[:top]
    cols = ["method", "samples", *keep]
    rows = [[it.label, n, *(means.get(k) for k in keep)] for it, means, n in per_method]
    return Table("module_times", "Mean seconds per sample in each traced module", cols, rows,
                 formats=dict.fromkeys(keep, ".3f"))
