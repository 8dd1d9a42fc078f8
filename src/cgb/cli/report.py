"""``cgb report``: Table 1, per-relation and per-change-status tables and plots of runs."""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from cgb.cli._common import check_out_dir, fail, print_json, warn


def register(app: typer.Typer) -> None:
    @app.command("report")
    def report_cmd(
        runs: list[Path] = typer.Argument(..., help="Run folders (each with results.sqlite)."),
        json_out: bool = typer.Option(False, "--json", help="Print the metrics as JSON instead of tables."),
        out: Path = typer.Option(None, "--out", "-o", help="Write Markdown, CSV, JSON and PNGs here "
                                 "(default: RUN/report for a single run)."),
        plots: bool = typer.Option(True, "--plots/--no-plots", help="Write PNG plots."),
        maps: int = typer.Option(3, "--maps", help="Top-down maps for the first N samples of each run."),
        map_samples: str = typer.Option(None, "--map-samples", help="Comma-separated sample ids to map."),
        modules: bool = typer.Option(False, "--modules", help="Also print module success and time tables."),
        html_out: bool = typer.Option(False, "--html", help="Also write a self-contained HTML page "
                                      "(tables, plots, episode gallery) as OUT/index.html."),
        episodes: int = typer.Option(4, "--episodes", help="Episodes per run in the HTML gallery."),
        quiet: bool = typer.Option(False, "--quiet", "-q", help="No status line about the files written."),
    ) -> None:
        """Summarise runs in the paper's Table 1 layout; every number's meaning is in the legend under its table.

        Costs appear in both units: the mean per sample, and in brackets the
        paper's unit (total over the samples / 1000), which its Table 1 uses.
        """
        from cgb.report import tables as R

        try:
            data = [R.load_run(r) for r in runs]
        except (FileNotFoundError, ValueError) as e:
            fail(str(e))
        items = R.summaries(data)
        if not items:
            fail("no result rows in " + ", ".join(map(str, runs)))
        if out is not None:
            check_out_dir(out)
        elif len(runs) == 1:
            check_out_dir(runs[0] / "report", "report folder", "; pass --out DIR")
        tables = R.build_tables(items)
        if modules:
            from cgb.report.diagnostics import module_success_table, module_time_table

            tables += [module_success_table(items), module_time_table(items)]
        from cgb.run.provenance import mixed_benchmarks, report_provenance

        warning = mixed_benchmarks(data)
        if warning:
            warn(warning)
        if json_out:
            print_json(R.report_json(items, data))
        else:
            R.print_tables(tables, perception=len({it.perception for it in items}) > 1)
            if not quiet:
                import shutil
                import textwrap

                width = shutil.get_terminal_size((100, 24)).columns if sys.stdout.isatty() else 100
                for line in report_provenance(data, items):
                    typer.echo(textwrap.fill(f"provenance: {line}", width - 1, subsequent_indent="    "))
        target = out if out is not None else (runs[0] / "report" if len(runs) == 1 else None)
        if target is not None:
            ids = [s for s in map_samples.split(",") if s] if map_samples else None
            files = R.write_report(items, target, tables, plots=plots, maps=maps, map_samples=ids,
                                   runs=data)
            if html_out:
                from cgb.report.html import write_html

                page = write_html(
                    items, data, Path(target), tables, episodes=episodes,
                    plots={"accuracy vs cost": Path(target) / "accuracy_vs_cost.png",
                           "per-relation accuracy": Path(target) / "relations.png"},
                )
                files.append(page)
            if not json_out and not quiet:
                typer.echo(f"wrote {len(files)} files to {target}")
        elif html_out:
            fail("--html with several runs needs --out DIR")
