"""Reports over runs: the paper's Table 1 layout, per-relation and per-change-status accuracy.

Everything here returns data (``Table``, ``RunSummary``); printing and file
formats are separate functions, so other views (an HTML report, a module-
diagnostics table) can be built from the same ``summaries`` and added to
``build_tables`` / ``write_report``.
"""

from __future__ import annotations

import csv
import io
import json
import sys
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

from cgb.benchmark.record import RELATIONS
from cgb.eval.metrics import Summary, summarize
from cgb.eval.store import ResultStore
from cgb.eval.types import RunData, RunSummary, Table


def load_run(path: str | Path) -> RunData:
    """Read ``RUN/config.json`` (if present) and ``RUN/results.sqlite``."""
    p = Path(path)
    db = p / "results.sqlite" if p.is_dir() else p
    if not db.is_file():
        raise FileNotFoundError(f"{db}: no results store (is {p} a run folder?)")
    cfg_path = db.parent / "config.json"
    try:
        config = json.loads(cfg_path.read_text()) if cfg_path.is_file() else {}
    except json.JSONDecodeError as e:
        raise ValueError(f"{cfg_path}: invalid JSON ({e.msg})") from None
    with ResultStore(db, readonly=True) as s:
        rows = s.rows()
    return RunData(db.parent, config, rows)


def summaries(runs: Iterable[RunData]) -> list[RunSummary]:
    """One summary per (run, method, perception, config hash), in input order."""
    out: list[RunSummary] = []
    for run in runs:
        groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
        for r in run.rows:
            groups.setdefault((r["method"], r["perception"], r["config_hash"]), []).append(r)
        # A failed row may carry the placeholder perception; fold it into its config's group.
        named = {(m, h): p for (m, p, h) in groups if p != "unknown"}
        merged: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
        for (m, p, h), rows in groups.items():
            key = (m, named.get((m, h), p), h)
            merged.setdefault(key, []).extend(rows)
        options = run.config.get("method_options") or {}
        for (m, p, h), rows in merged.items():
            it = RunSummary(m, p, h, run.path, summarize(rows), rows)
            if options and h == run.config.get("config_hash"):  # ablation rows say what they change
                it.label = f"{m} [{', '.join(f'{k}={v}' for k, v in sorted(options.items()))}]"
            out.append(it)
    _disambiguate(out)
    return out


def _disambiguate(items: list[RunSummary]) -> None:
    """Label groups that share a method name by perception, then by config hash."""
    by_method: dict[str, list[RunSummary]] = {}
    for it in items:
        by_method.setdefault(it.label, []).append(it)
    for group in by_method.values():
        if len(group) < 2:
            continue
        vlms = {it.perception.split(",")[0] for it in group}
        perceptions = {it.perception for it in group}
        for it in group:
            if len(vlms) == len(group):
                tag = it.perception.split(",")[0].removeprefix("vlm=")
            elif len(perceptions) == len(group):
                tag = it.perception
            else:
                tag = it.config_hash[:6]
            it.label = f"{it.label} [{tag}]"


def _pct(x: float) -> float:
    return 100.0 * x


def _pct_of(acc: Any, name: str) -> float | None:
    """Accuracy in percent; None (shown as '-') for a group without samples."""
    return _pct(getattr(acc, name)) if acc.n else None


def table1(items: Sequence[RunSummary]) -> Table:
    """The paper's Table 1: accuracy overall/unique/multiple and exploration cost.

    Costs: per-sample means in seconds, and beside them the paper's unit
    (totals over the run's samples, in 1,000 s); C_a is a per-sample mean.
    """
    cols = ["method", "perception", "n", "failed",
            "acc25", "acc25_unique", "acc25_multiple", "acc50", "acc50_unique", "acc50_multiple",
            "C_a", "C_trans_s", "C_trans_ks", "C_rot_s", "C_rot_ks", "C_m_s", "C_m_ks"]
    rows = []
    for it in items:
        s, c = it.summary, it.summary.cost
        rows.append([
            it.label, it.perception, s.n, s.failed + s.missing,
            *(_pct_of(a, "acc25") for a in (s.overall, s.unique, s.multiple)),
            *(_pct_of(a, "acc50") for a in (s.overall, s.unique, s.multiple)),
            c.mean("actions"), c.mean("trans_s"), c.paper("trans_s"), c.mean("rot_s"),
            c.paper("rot_s"), c.mean("total_s"), c.paper("total_s"),
        ])
    fmts = {k: ".1f" for k in cols[4:10]}
    fmts.update({"C_a": ".2f", "C_trans_s": ".1f", "C_rot_s": ".1f", "C_m_s": ".1f",
                 "C_trans_ks": ".2f", "C_rot_ks": ".2f", "C_m_ks": ".2f"})
    return Table("table1", "Accuracy (%) and exploration cost (s per sample; paper unit: total ks)",
                 cols, rows, fmts)


def _group_table(items: Sequence[RunSummary], name: str, title: str,
                 groups: Callable[[Summary], dict[str, Any]], order: Sequence[str] = ()) -> Table:
    keys: list[str] = list(order)
    for it in items:
        keys += [k for k in groups(it.summary) if k not in keys]
    keys = [k for k in keys if any(k in groups(it.summary) for it in items)]
    cols = ["method", "perception"] + [f"{k}@{t}" for k in keys for t in ("0.25", "0.5")] + \
           [f"{k}_n" for k in keys]
    rows = []
    for it in items:
        g = groups(it.summary)
        accs = []
        for k in keys:
            a = g.get(k)
            accs += [None, None] if a is None else [_pct(a.acc25), _pct(a.acc50)]
        rows.append([it.label, it.perception, *accs, *[(g[k].n if k in g else 0) for k in keys]])
    fmts = {c: ".1f" for c in cols if "@" in c}
    return Table(name, title, cols, rows, fmts)


def relation_table(items: Sequence[RunSummary]) -> Table:
    return _group_table(items, "relations", "Accuracy (%) per relation",
                        lambda s: s.by_relation, RELATIONS)


def coarse_table(items: Sequence[RunSummary]) -> Table:
    return _group_table(items, "coarse", "Accuracy (%) per coarse relation type",
                        lambda s: s.by_coarse, ("horizontal", "vertical", "support", "between"))


def status_table(items: Sequence[RunSummary]) -> Table:
    def groups(s: Summary) -> dict[str, Any]:
        out = {f"target_{k}": v for k, v in s.by_target_status.items()}
        out.update({f"anchor_{k}": v for k, v in s.by_anchor_status.items()})
        return out

    return _group_table(items, "change_status", "Accuracy (%) per change status", groups,
                        ("target_static", "target_moved", "target_added", "anchor_static", "anchor_moved", "anchor_added"))


#: Table builders of ``build_tables``, in display order; others may append (e.g. module diagnostics).
TABLE_BUILDERS: list[Callable[[Sequence[RunSummary]], Table]] = [
    table1, relation_table, coarse_table, status_table,
]


def build_tables(items: Sequence[RunSummary]) -> list[Table]:
    return [b(items) for b in TABLE_BUILDERS]


# -- rendering ------------------------------------------------------------------
def _f(v: Any, fmt: str) -> str:
    return "-" if v is None else format(v, fmt)


def compact(t: Table) -> Table:
    """A display form: Table 1 with accuracies as ``all / unique / multiple`` and costs as
    ``s per sample (paper ks)``; group tables with ``Acc@0.25 / Acc@0.5 (n)`` per group."""
    rec = t.records()
    if t.name == "table1":
        cols = ["method", "perception", "n", "failed", "Acc@0.25 all/uni/mul", "Acc@0.5 all/uni/mul",
                "C_a", "C_trans s (ks)", "C_rot s (ks)", "C_m s (ks)"]
        rows = []
        for r in rec:
            acc = [" / ".join(_f(r[f"{a}{g}"], ".1f") for g in ("", "_unique", "_multiple"))
                   for a in ("acc25", "acc50")]
            cost = [f"{_f(r[f'{c}_s'], '.1f')} ({_f(r[f'{c}_ks'], '.2f')})" for c in ("C_trans", "C_rot", "C_m")]
            rows.append([r["method"], r["perception"], r["n"], r["failed"], *acc, _f(r["C_a"], ".2f"), *cost])
        return Table(t.name, t.title, cols, rows)
    keys = [c[:-2] for c in t.columns if c.endswith("_n")]
    if not keys:
        return t
    cols = ["method", "perception", *keys]
    rows = [[r["method"], r["perception"],
             *(f"{_f(r[f'{k}@0.25'], '.1f')} / {_f(r[f'{k}@0.5'], '.1f')} ({r[f'{k}_n']})" for k in keys)]
            for r in rec]
    return Table(t.name, t.title + " — Acc@0.25 / Acc@0.5 (n)", cols, rows)


def to_markdown(t: Table) -> str:
    head = "| " + " | ".join(t.columns) + " |"
    sep = "|" + "|".join("---" for _ in t.columns) + "|"
    body = ["| " + " | ".join(t.cell(i, v) for i, v in enumerate(r)) + " |" for r in t.rows]
    return "\n".join([f"### {t.title}", "", head, sep, *body, ""])


def to_csv(t: Table) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(t.columns)
    w.writerows([["" if v is None else v for v in r] for r in t.rows])
    return buf.getvalue()


def print_table(t: Table, console: Any = None) -> None:
    from rich.console import Console
    from rich.table import Table as RichTable

    # Piped output (CI logs, `| tee`) gets a wide console instead of 80 columns of wrapped cells.
    console = console or Console(width=None if sys.stdout.isatty() else 180)
    t = compact(t)
    rt = RichTable(title=t.title)
    for c in t.columns:
        rt.add_column(c, justify="left" if c in ("method", "perception") else "right", overflow="fold")
    for r in t.rows:
        rt.add_row(*(t.cell(i, v) for i, v in enumerate(r)))
    console.print(rt)


def report_json(items: Sequence[RunSummary]) -> list[dict[str, Any]]:
    return [
        {"run": str(it.run), "method": it.method, "perception": it.perception,
         "config_hash": it.config_hash, **it.summary.to_dict()}
        for it in items
    ]


def write_report(items: Sequence[RunSummary], out: str | Path, tables: Sequence[Table] | None = None,
                 *, plots: bool = True, maps: int = 3, map_samples: Sequence[str] | None = None,
                 runs: Sequence[RunData] = ()) -> list[Path]:
    """Write Markdown, CSV, JSON and PNG plots to ``out``; returns the files written."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tables = list(tables) if tables is not None else build_tables(items)
    files: list[Path] = []
    md = out / "report.md"
    md.write_text("\n".join(to_markdown(compact(t)) for t in tables))
    files.append(md)
    for t in tables:
        p = out / f"{t.name}.csv"
        p.write_text(to_csv(t))
        files.append(p)
    j = out / "summary.json"
    j.write_text(json.dumps(report_json(items), indent=2, sort_keys=True))
    files.append(j)
    if plots:
        from cgb.eval import plots as P

        files.append(P.plot_accuracy_vs_cost(items, out / "accuracy_vs_cost.png"))
        files.append(P.plot_relation_bars(items, out / "relations.png"))
        for run in runs:
            files += P.plot_maps(run, out / "maps", count=maps, sample_ids=map_samples)
    return files
