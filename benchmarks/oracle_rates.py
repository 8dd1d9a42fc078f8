"""Module success rates of methods under each oracle noise preset, beside the paper's.

Usage::

    python benchmarks/oracle_rates.py BENCH [--methods mcg] [--noise none,paper,vlm]
        [--runs DIR] [--workers 2] [--limit N] [--detail high] [--fit] [--json | --markdown]

Each method runs on BENCH (a built benchmark, e.g. ``cgb synth`` + ``cgb
build``) with the oracle VLM, detector and segmenter of each preset, through
the project's runner into ``DIR/<method>-<preset>[-low]`` (resumable: a second
call reuses finished rows; delete the folder after changing the oracle). The
module table comes from the rows' module diagnostics with
``cgb.report.diagnostics.module_table``, the same code ``cgb report --modules``
uses: the paper's chain (VP, then VCI, OD, SRI, MP each over the episodes
where every earlier stage was right), with 95% Wilson intervals.

``--fit`` suggests base rates for the ``vlm`` preset from the ``none`` and
``vlm`` runs of MCG: for VCI, OD and SRI it assumes the noisy error is the
noise-free error e0 plus (1 - e0) x the mean noise probability p, and shifts
the base rate's logit by logit(p wanted) - logit(p measured) to bring the rate
to the paper's 80 / 89 / 96. Nothing is fitted per method.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from cgb.perception.factory import PerceptionConfig
from cgb.perception.oracle.noise import PRESETS
from cgb.report.diagnostics import (
    ABBREVIATIONS,
    PAPER_RATES,
    TABLE_ORDER,
    format_rate,
    module_table,
)
from cgb.report.tables import load_run
from cgb.run.names import TITLES
from cgb.run.runner import RunConfig, run

#: The fitted modules and the base rate of the ``vlm`` preset each is fitted with.
FITTED = {"image_choice": "image_choice_error", "detection": "miss_rate", "box_choice": "box_choice_error"}


def run_folder(runs: Path, method: str, noise: str, detail: str) -> Path:
    return runs / f"{method}-{noise}" if detail == "high" else runs / f"{method}-{noise}-{detail}"


def evaluate(bench: Path, runs: Path, method: str, noise: str, detail: str, workers: int,
             limit: int | None) -> dict:
    out = run_folder(runs, method, noise, detail)
    cfg = RunConfig(bench=bench, out=out, method=method, workers=workers, limit=limit,
                    perception=PerceptionConfig(noise=noise, detail=detail))
    t0 = time.perf_counter()
    outcome = run(cfg, progress=False)
    rows = [r for r in load_run(out).rows if r.get("config_hash") == cfg.hash]
    ious = np.array([float(r.get("iou") or 0.0) for r in rows])
    uniq = np.array([bool(r.get("unique")) for r in rows], bool)
    acc = {}
    for name, sel in (("unique", uniq), ("multiple", ~uniq)):
        for t in (25, 50):
            acc[f"{name}{t}"] = 100 * float(np.mean(ious[sel] >= t / 100)) if sel.any() else math.nan
    return {
        **acc, "n_unique": int(uniq.sum()), "n_multiple": int((~uniq).sum()),
        "total_actions": float(sum(r.get("actions") or 0 for r in rows)),
        "total_motion_s": float(sum(r.get("total_s") or 0.0 for r in rows)),
        "method": method, "noise": noise, "detail": detail, "samples": len(rows), "failed": outcome.failed,
        "acc25": 100 * float(np.mean(ious >= 0.25)) if len(rows) else math.nan,
        "acc50": 100 * float(np.mean(ious >= 0.5)) if len(rows) else math.nan,
        "actions": float(np.mean([r.get("actions") or 0 for r in rows])) if rows else math.nan,
        "motion_s": float(np.mean([r.get("total_s") or 0.0 for r in rows])) if rows else math.nan,
        "modules": module_table([r.get("modules") for r in rows if isinstance(r.get("modules"), dict)]),
        "seconds": round(time.perf_counter() - t0, 1),
    }


def print_table(results: list[dict]) -> None:
    cols = [ABBREVIATIONS[m] for m in TABLE_ORDER]
    print(f"{'method/preset':<16} {'Acc25':>5} {'Acc50':>5} {'C_a':>6} " + "  ".join(f"{c:>17}" for c in cols))
    for r in results:
        cells = [format_rate(r["modules"][m], intervals=True) or "-" for m in TABLE_ORDER]
        name = f"{r['method']}/{r['noise']}" + ("/low" if r["detail"] == "low" else "")
        print(f"{name:<16} {r['acc25']:5.1f} {r['acc50']:5.1f} {r['actions']:6.1f} "
              + "  ".join(f"{c:>17}" for c in cells))
    print(f"{'paper (MCG)':<16} {36.8:5.1f} {'':>5} {'':>6} "
          + "  ".join(f"{PAPER_RATES[m]:>17}" for m in TABLE_ORDER))
    print("rate [95% interval] (episodes counted); QAS, QCS over all episodes, VP..MP each over the "
          "episodes where every earlier stage was right; C_a = observations per sample")


#: The paper's Table 1 (GPT-4.1, high detail; low detail in brackets): Acc@0.25 / @0.5 overall,
#: unique, multiple; C_a and C_m in its unit (totals over 250 samples / 1000).
PAPER_TABLE1 = {
    "wg": ("Wandering Grounding", "32.4 / 12.8 (24.8 / 10.8)", "38.7 / 16.0", "23.0 / 8.0", "44.23", "17.51"),
    "crg": ("Central Rotation Grounding", "17.2 / 6.8 (16.8 / 6.0)", "18.0 / 8.0", "16.0 / 5.0", "18.00", "1.70"),
    "mog": ("Memory-Only Grounding", "26.0 / 12.4 (20.8 / 10.0)", "26.7 / 11.3", "25.0 / 14.0", "0.00", "0.00"),
    "mcg": ("Mem-ChangingGrounder", "36.8 / 18.0 (29.2 / 14.8)", "42.7 / 19.3", "28.0 / 16.0", "8.47", "9.76"),
    "crop3d": ("3D-VisTA, memory-cropped", "33.2 / -", "-", "-", "18 (per sample)", "-"),
}


def print_markdown(results: list[dict]) -> None:
    """Table 1 layout (ours beside the paper's) and the module table, as Markdown."""
    print("| method | perception | n | Overall @0.25 / @0.5 | Unique | Multiple | C_a | C_m (s) "
          "| C_a, C_m (paper unit) | paper: Overall | paper: Unique | paper: Multiple | paper: C_a | paper: C_m |")
    print("|" + " --- |" * 14)
    for r in results:
        paper = PAPER_TABLE1.get(r["method"], (TITLES.get(r["method"], r["method"]), "-", "-", "-", "-", "-"))
        name = f"oracle/{r['noise']}" + ("/low" if r["detail"] == "low" else "")
        print(f"| {paper[0]} ({r['method']}) | {name} | {r['samples']} | {r['acc25']:.1f} / {r['acc50']:.1f} "
              f"| {r['unique25']:.1f} / {r['unique50']:.1f} | {r['multiple25']:.1f} / {r['multiple50']:.1f} "
              f"| {r['actions']:.1f} | {r['motion_s']:.1f} "
              f"| {r['total_actions'] / 1000:.2f}, {r['total_motion_s'] / 1000:.2f} | " + " | ".join(paper[1:]) + " |")
    print()
    cols = [ABBREVIATIONS[m] for m in TABLE_ORDER]
    print("| method | perception | " + " | ".join(cols) + " |")
    print("|" + " --- |" * (len(cols) + 2))
    for r in results:
        name = f"oracle/{r['noise']}" + ("/low" if r["detail"] == "low" else "")
        cells = [format_rate(r["modules"][m], intervals=True) or "-" for m in TABLE_ORDER]
        print(f"| {r['method']} | {name} | " + " | ".join(cells) + " |")
    print("| paper (MCG, GPT-4.1, 50 samples) | | " + " | ".join(str(PAPER_RATES[m]) for m in TABLE_ORDER) + " |")


def logit(p: float) -> float:
    p = min(max(p, 1e-4), 1 - 1e-4)
    return math.log(p / (1 - p))


def suggest_rates(none: dict, vlm: dict) -> dict[str, float]:
    """New ``vlm`` base rates bringing MCG's VCI / OD / SRI to the paper's (see module doc)."""
    out = {}
    for module, field in FITTED.items():
        e0 = 1 - none["modules"][module]["rate"] / 100
        e1 = 1 - vlm["modules"][module]["rate"] / 100
        want = 1 - PAPER_RATES[module] / 100
        p_now = (e1 - e0) / max(1e-6, 1 - e0)
        p_want = (want - e0) / max(1e-6, 1 - e0)
        base = getattr(PRESETS["vlm"], field)
        out[field] = 1 / (1 + math.exp(-(logit(base) + logit(p_want) - logit(p_now))))
    return out


def _fail(message: str) -> None:
    """Bad input: one line on stderr, exit status 2."""
    print(message, file=sys.stderr)
    raise SystemExit(2)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bench", type=Path)
    ap.add_argument("--methods", default="mcg")
    ap.add_argument("--noise", default="none,paper,vlm")
    ap.add_argument("--runs", type=Path, default=Path("runs/oracle-rates"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--limit", type=int, default=None)
    ap.add_argument("--detail", default="high", choices=("high", "low"))
    ap.add_argument("--fit", action="store_true", help="suggest vlm base rates from MCG's none and vlm runs")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--markdown", action="store_true", help="Table 1 beside the paper's and the module table")
    args = ap.parse_args()
    unknown = sorted(set(args.noise.split(",")) - set(PRESETS))
    if unknown:
        _fail(f"--noise: unknown preset(s) {', '.join(unknown)}; choose from {', '.join(PRESETS)}")
    results = []
    for method in args.methods.split(","):
        for noise in args.noise.split(","):
            try:
                res = evaluate(args.bench, args.runs, method, noise, args.detail, args.workers, args.limit)
            except (FileNotFoundError, ValueError, KeyError) as e:
                _fail(f"oracle_rates: {e}")
            results.append(res)
            print(f"{method}/{noise}: {res['samples']} samples ({res['failed']} failed), {res['seconds']} s",
                  flush=True)
    if args.json:
        print(json.dumps(results, indent=1, default=float))
    elif args.markdown:
        print_markdown(results)
    else:
        print_table(results)
    if args.fit:
        by = {(r["method"], r["noise"]): r for r in results}
        if ("mcg", "none") not in by or ("mcg", "vlm") not in by:
            _fail("--fit needs --methods mcg and --noise none,vlm")
        print("suggested vlm base rates:", {k: round(v, 4) for k, v in suggest_rates(
            by[("mcg", "none")], by[("mcg", "vlm")]).items()})


if __name__ == "__main__":
    main()
