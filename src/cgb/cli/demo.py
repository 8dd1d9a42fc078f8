"""``cgb demo``: the whole benchmark on the embedded synthetic root (what ``make demo`` runs).

1. generate the fixed-seed synthetic changing rooms (reused when complete);
2. build the benchmark: descriptions, test samples balanced over the seven
   relations, memory frames of every S_p and the scan sequence of every S_c;
3. run WG, CRG, MOG and MCG under the oracle perception (noise preset ``vlm``);
4. print the paper's Table 1 layout and write the report (Markdown, CSV, PNG
   plots, and a self-contained HTML page with an episode gallery).

Every stage resumes: a second run reuses the scenes, the rendered memory and
the finished result rows.
"""

from __future__ import annotations

import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import typer

DEMO_METHODS = ("cag", "mcg", "wg", "crg", "mog")


@dataclass(frozen=True)
class DemoPlan:
    """Sizes of a demo run."""

    scenes: int
    """Synthetic scenes (each with 1-3 rescans)."""
    samples: int
    """Test samples, balanced over the 7 relation types (a scarce type's shortfall goes to the others)."""
    memory_size: tuple[int, int]
    """Memory and observation resolution (width, height); the ScanNet camera scaled."""
    episodes: int
    """Episodes per method in the HTML gallery."""


FULL = DemoPlan(scenes=8, samples=48, memory_size=(648, 484), episodes=3)
QUICK = DemoPlan(scenes=4, samples=14, memory_size=(324, 242), episodes=2)


def scene_summary_line(root: Path) -> str:
    """One line about the generated root: scenes, scans, objects, categories, changes."""
    from cgb.scenes import load_root
    from cgb.scenes.synthetic.generator import summarize

    s = summarize(load_root(root))
    moved = sum(c.get("moved", 0) for c in s["changes"])
    removed = sum(c.get("removed", 0) for c in s["changes"])
    added = sum(c.get("added", 0) for c in s["changes"])
    kinds = ", ".join(f"{k} {n}" for k, n in s["kinds"].items())
    return (f"{s['scenes']} scenes ({kinds}), {s['scans']} scans, {s['objects']} objects in "
            f"{len(s['categories'])} categories; rescans: {moved} moved, {removed} removed, {added} added")


def run_demo(out: Path, plan: DemoPlan, *, workers: int = 2, noise: str = "vlm", progress: bool = True) -> Path:
    """Run every stage into ``out``; returns the HTML report's path."""
    from cgb.benchmark.build import build_benchmark
    from cgb.geometry import Intrinsics
    from cgb.perception.factory import PerceptionConfig
    from cgb.report import tables as R
    from cgb.report.diagnostics import module_success_table
    from cgb.report.html import write_html
    from cgb.run.identity import MixedRun
    from cgb.run.runner import RunConfig, run
    from cgb.scenes.synthetic.generator import demo_root

    t0 = time.time()
    typer.secho(f"[1/4] synthetic changing rooms ({plan.scenes} scenes)", bold=True)
    root = demo_root(out / "scenes", n_scenes=plan.scenes)
    typer.echo("      " + scene_summary_line(root))
    typer.secho("[2/4] benchmark: descriptions, samples, memory frames", bold=True)
    bench = out / "bench"
    manifest = build_benchmark(
        root, bench, n_samples=plan.samples, workers=workers, seed=0, progress=progress,
        intrinsics=Intrinsics.scannet().scaled(*plan.memory_size), overwrite=True,  # the demo's own folder
    )
    counts = getattr(manifest, "counts", None) or {}
    typer.echo(f"      {counts.get('samples', '?')} samples, {counts.get('descriptions', '?')} descriptions "
               f"({time.time() - t0:.0f} s so far)")
    typer.secho(f"[3/4] methods under the oracle perception (noise {noise}): {', '.join(DEMO_METHODS)}", bold=True)
    runs = []
    for method in DEMO_METHODS:
        cfg = RunConfig(
            bench=bench, out=out / "runs" / method, method=method,
            perception=PerceptionConfig(noise=noise), workers=workers,
        )
        try:
            outcome = run(cfg, progress=progress)
        except MixedRun as e:  # the demo's own folder, of an earlier benchmark or cgb: start it again
            typer.echo(f"      {method}: the earlier results are of another {'; '.join(e.differences)}; running again")
            shutil.rmtree(cfg.out)
            outcome = run(cfg, progress=progress)
        typer.echo(f"      {method}: {outcome.done} run, {outcome.skipped} reused, {outcome.failed} failed "
                   f"({outcome.seconds:.0f} s)")
        runs.append(cfg.out)
    typer.secho("[4/4] report", bold=True)
    data = [R.load_run(r) for r in runs]
    items = R.summaries(data)
    tables = [*R.build_tables(items), module_success_table(items)]
    R.print_tables(tables[:1] + tables[-1:])
    target = out / "report"
    R.write_report(items, target, tables, plots=True, maps=0, runs=data)
    page = write_html(
        items, data, target, tables, episodes=plan.episodes, title="ChangingGrounding demo",
        plots={"accuracy vs cost": target / "accuracy_vs_cost.png", "per-relation accuracy": target / "relations.png"},
    )
    typer.echo(f"report: {page}  (total {time.time() - t0:.0f} s)")
    return page


def register(app: typer.Typer) -> None:
    @app.command("demo")
    def demo_cmd(
        out: Path = typer.Option(Path("out/demo"), "--out", "-o", help="Folder of the demo outputs."),
        quick: bool = typer.Option(False, "--quick", help="A smaller demo (4 scenes, 14 samples, smaller images)."),
        workers: int = typer.Option(2, "--workers", "-j", help="Worker processes (>= 1)."),
        quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bars."),
        no_progress: bool = typer.Option(False, "--no-progress", hidden=True, help="Old spelling of --quiet."),
    ) -> None:
        """Generate rooms, build the benchmark, run WG/CRG/MOG/MCG, print Table 1, write the report."""
        from cgb.cli._common import at_least, not_stdout, one_of_old_new

        not_stdout("--out", out, "a folder", "a folder name")
        quiet = bool(one_of_old_new("--no-progress", no_progress, "--quiet", quiet))
        at_least("--workers", workers, 1)
        run_demo(out, QUICK if quick else FULL, workers=workers, progress=not quiet)
