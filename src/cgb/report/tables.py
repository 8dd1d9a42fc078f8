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
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

from cgb.benchmark.record import RELATIONS
from cgb.csvsafe import formula_safe
from cgb.report import plots as P
from cgb.report.display import compact, display, print_table, print_tables, to_markdown  # noqa: F401
from cgb.report.metrics import Summary, summarize
from cgb.report.types import RunData, RunSummary, Table
from cgb.run.names import method_name, method_title, short_label
from cgb.run.provenance import mixed_benchmarks, report_provenance
from cgb.run.store import ResultStore
from cgb.scenes.errors import atomic_write, clean_stale_temps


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
            cfg = run.config if h == run.config.get("config_hash") else {}
            name = method_name(m, cfg)
            it = RunSummary(m, p, h, run.path, summarize(rows), rows, name=name,
                            title=method_title(name, m, cfg))
            if options and cfg:  # ablation rows say what they change
                it.tags.append(", ".join(f"{k}={v}" for k, v in sorted(options.items())))
            it.label = short_label(it.name, it.tags)
            out.append(it)
    _disambiguate(out)
    return out


def _disambiguate(items: list[RunSummary]) -> None:
    """Tag groups that share a label by perception, then by config hash."""
    by_label: dict[str, list[RunSummary]] = {}
    for it in items:
        by_label.setdefault(it.label, []).append(it)
    for group in by_label.values():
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
            it.tags.append(tag)
            it.label = short_label(it.name, it.tags)


def _pct(x: float) -> float:
    return 100.0 * x


def _pct_of(acc: Any, name: str) -> float | None:
    """Accuracy in percent; None (shown as '-') for a group without samples."""
    return _pct(getattr(acc, name)) if acc.n else None


def table1(items: Sequence[RunSummary]) -> Table:
    """The paper's Table 1: accuracy overall/unique/multiple and exploration cost.

    Costs in both units: per-sample means (C_a actions, the others seconds)
    and the paper's unit, the total over the run's samples / 1000 (C_a_k:
    thousands of actions; *_ks: thousands of seconds).
    """
    cols = ["method", "display", "perception", "n", "failed",
            "acc25", "acc25_unique", "acc25_multiple", "acc50", "acc50_unique", "acc50_multiple",
            "C_a", "C_a_k", "C_trans_s", "C_trans_ks", "C_rot_s", "C_rot_ks", "C_m_s", "C_m_ks"]
    rows = []
    for it in items:
        s, c = it.summary, it.summary.cost
        rows.append([
            it.label, it.display, it.perception, s.n, s.failed + s.missing,
            *(_pct_of(a, "acc25") for a in (s.overall, s.unique, s.multiple)),
            *(_pct_of(a, "acc50") for a in (s.overall, s.unique, s.multiple)),
            c.mean("actions"), c.paper("actions"), c.mean("trans_s"), c.paper("trans_s"), c.mean("rot_s"),
            c.paper("rot_s"), c.mean("total_s"), c.paper("total_s"),
        ])
    fmts = {k: ".1f" for k in cols[5:11]}
    fmts.update({"C_a": ".2f", "C_a_k": ".3f", "C_trans_s": ".1f", "C_rot_s": ".1f", "C_m_s": ".1f",
                 "C_trans_ks": ".2f", "C_rot_ks": ".2f", "C_m_ks": ".2f"})
    return Table("table1", "Accuracy (%) and exploration cost (per sample; paper unit: total / 1000)",
                 cols, rows, fmts)


def _group_table(items: Sequence[RunSummary], name: str, title: str,
                 groups: Callable[[Summary], dict[str, Any]], order: Sequence[str] = ()) -> Table:
    keys: list[str] = list(order)
    for it in items:
        keys += [k for k in groups(it.summary) if k not in keys]
    keys = [k for k in keys if any(k in groups(it.summary) for it in items)]
    cols = ["method", "display", "perception"] + [f"{k}@{t}" for k in keys for t in ("0.25", "0.5")] + \
           [f"{k}_n" for k in keys]
    rows = []
    for it in items:
        g = groups(it.summary)
        accs = []
        for k in keys:
            a = g.get(k)
            accs += [None, None] if a is None else [_pct(a.acc25), _pct(a.acc50)]
        rows.append([it.label, it.display, it.perception, *accs, *[(g[k].n if k in g else 0) for k in keys]])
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


def to_csv(t: Table) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow([formula_safe(c) for c in t.columns])
    w.writerows([["" if v is None else formula_safe(v) for v in r] for r in t.rows])
    return buf.getvalue()


UNITS = {
    "accuracy": "percent of samples (Acc@0.25, Acc@0.5), as in the tables",
    "per_sample": "mean over the samples: C_a in actions, C_trans/C_rot/C_m in seconds",
    "paper": "the paper's Table 1 unit: total over the samples / 1000 (thousands of actions or seconds)",
}


def _acc_json(acc: Any) -> dict[str, Any]:
    return {"n": acc.n, "acc25": _pct_of(acc, "acc25"), "acc50": _pct_of(acc, "acc50")}


def report_json(items: Sequence[RunSummary], runs: Sequence[RunData] = ()) -> dict[str, Any]:
    """The report as JSON, in the tables' units (``units`` says which), with provenance."""
    out = []
    for it in items:
        s, c = it.summary, it.summary.cost
        groups = {name: {k: _acc_json(a) for k, a in getattr(s, name).items()}
                  for name in ("by_relation", "by_coarse", "by_target_status", "by_anchor_status")}
        cost = {key: {"per_sample": c.mean(field), "paper": c.paper(field)}
                for key, field in (("C_a", "actions"), ("C_trans_s", "trans_s"), ("C_rot_s", "rot_s"),
                                   ("C_m_s", "total_s"))}
        out.append({
            "run": str(it.run), "method": it.method, "name": it.name, "title": it.title, "label": it.label,
            "display": it.display, "perception": it.perception, "config_hash": it.config_hash,
            "n": s.n, "failed": s.failed, "missing": s.missing, "no_prediction": s.no_prediction,
            "overall": _acc_json(s.overall), "unique": _acc_json(s.unique), "multiple": _acc_json(s.multiple),
            **groups, "cost": cost, "vlm_calls": s.vlm_calls, "cost_usd": s.cost_usd,
        })
    return {"units": UNITS, "methods": out, "provenance": report_provenance(runs, items),
            "warning": mixed_benchmarks(runs)}


def write_report(items: Sequence[RunSummary], out: str | Path, tables: Sequence[Table] | None = None,
                 *, plots: bool = True, maps: int = 3, map_samples: Sequence[str] | None = None,
                 runs: Sequence[RunData] = ()) -> list[Path]:
    """Write Markdown, CSV, JSON and PNG plots to ``out``; returns the files written."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for folder in (out, out / "maps"):  # what a report killed mid-write left
        clean_stale_temps(folder)
    tables = list(tables) if tables is not None else build_tables(items)
    files: list[Path] = []
    md = out / "report.md"
    perception = len({it.perception for it in items}) > 1
    parts = [to_markdown(d) for t in tables for d in display(t, perception=perception)]
    head = ["## Provenance", "", *(f"- {line}" for line in report_provenance(runs, items)), ""]
    warning = mixed_benchmarks(runs)
    if warning:
        head = [f"**Warning:** {warning}", "", *head]
    atomic_write(md, "\n".join([*head, *parts]))  # a full disk names the file and leaves the old one
    files.append(md)
    for t in tables:
        p = out / f"{t.name}.csv"
        atomic_write(p, to_csv(t))
        files.append(p)
    j = out / "summary.json"
    atomic_write(j, json.dumps(report_json(items, runs), indent=2, sort_keys=True))
    files.append(j)
    if plots:
        files.append(P.plot_accuracy_vs_cost(items, out / "accuracy_vs_cost.png"))
        files.append(P.plot_relation_bars(items, out / "relations.png"))
        for run in runs:
            files += P.plot_maps(run, out / "maps", count=maps, sample_ids=map_samples)
    return files
