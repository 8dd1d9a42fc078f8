"""``cgb export RUN [RUN ...] --format csv|jsonl|parquet``: one row per sample, for analysis elsewhere."""

from __future__ import annotations

from pathlib import Path

import typer

from cgb.cli._common import choice, fail


def register(app: typer.Typer) -> None:
    @app.command("export")
    def export_cmd(
        runs: list[Path] = typer.Argument(..., help="Run folders (each with results.sqlite)."),
        fmt: str = typer.Option("csv", "--format", "-f", help="csv | jsonl | parquet (parquet needs pyarrow: "
                                "pip install -e .[parquet])."),
        out: Path = typer.Option(None, "--out", "-o", help="File to write (default: RUN/results.FORMAT for "
                                 "one run; required for several)."),
        failed_only: bool = typer.Option(False, "--failed", help="Only the failed samples."),
        quiet: bool = typer.Option(False, "--quiet", "-q", help="No status line."),
    ) -> None:
        """Write one row per sample: boxes, IoU, costs, module outcomes, VLM usage and errors."""
        from cgb.eval.export import FORMATS, ExportError, flat_rows, write
        from cgb.eval.report import load_run

        choice("--format", fmt, FORMATS)
        if out is None and len(runs) > 1:
            fail("--out is required when exporting several runs")
        target = out if out is not None else runs[0] / f"results.{fmt}"
        if target.is_dir():
            fail(f"--out {target}: is a folder; give a file name")
        try:
            data = [load_run(r) for r in runs]
        except (FileNotFoundError, ValueError) as e:
            fail(str(e))
        modules = sorted({m for d in data for r in d.rows for m in (r.get("modules") or {}) if m != "error"})
        rows = [row for d in data for row in flat_rows(d, modules)]
        if failed_only:
            rows = [r for r in rows if r["status"] != "ok"]
        try:
            write(rows, target, fmt)
        except ExportError as e:
            fail(str(e))
        if not quiet:
            typer.echo(f"{len(rows)} rows -> {target}")
