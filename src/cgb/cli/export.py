"""``cgb export RUN [RUN ...] --format csv|jsonl|parquet``: one row per sample, for analysis elsewhere."""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from cgb.cli._common import choice, fail, is_stdout, not_stdout


def register(app: typer.Typer) -> None:
    @app.command("export")
    def export_cmd(
        runs: list[Path] = typer.Argument(..., help="Run folders (each with results.sqlite)."),
        # "\\[" keeps the brackets: rich reads "[parquet]" in a help text as a style tag and drops it.
        fmt: str = typer.Option("csv", "--format", "-f", help="csv | jsonl | parquet (parquet needs pyarrow: "
                                "pip install -e .\\[parquet])."),
        out: Path = typer.Option(None, "--out", "-o", help="File to write, or - for stdout (csv, jsonl) "
                                 "(default: RUN/results.FORMAT for one run; required for several)."),
        failed_only: bool = typer.Option(False, "--failed", help="Only the failed samples."),
        quiet: bool = typer.Option(False, "--quiet", "-q", help="No status line."),
    ) -> None:
        """Write one row per sample: boxes, IoU, costs, module outcomes, VLM usage and errors.

        With --out - the rows go to stdout (csv or jsonl; the status line then
        goes to stderr), e.g. cgb export RUN -o - | head.
        """
        from cgb.report.export import (
            FORMATS,
            TEXT_FORMATS,
            ExportError,
            check_not_run_file,
            flat_rows,
            write,
            write_stream,
        )
        from cgb.report.tables import load_run

        choice("--format", fmt, FORMATS)
        if out is None and len(runs) > 1:
            fail("--out is required when exporting several runs")
        to_stdout = is_stdout(out)
        if fmt not in TEXT_FORMATS:
            not_stdout("--out", out, f"{fmt} (binary)", f"a file name, or --format {' | '.join(TEXT_FORMATS)}")
        target = out if out is not None else runs[0] / f"results.{fmt}"
        if not to_stdout and target.is_dir():
            fail(f"--out {target}: is a folder; give a file name")
        try:
            if not to_stdout:
                check_not_run_file(target, runs)
        except ExportError as e:
            fail(str(e))
        try:
            data = [load_run(r) for r in runs]
        except (FileNotFoundError, ValueError) as e:
            fail(str(e))
        modules = sorted({m for d in data for r in d.rows for m in (r.get("modules") or {}) if m != "error"})
        rows = [row for d in data for row in flat_rows(d, modules)]
        if failed_only:
            rows = [r for r in rows if r["status"] != "ok"]
        try:
            if to_stdout:
                write_stream(rows, sys.stdout, fmt)
                sys.stdout.flush()
            else:
                write(rows, target, fmt)
        except ExportError as e:
            fail(str(e))
        if not quiet:
            typer.echo(f"{len(rows)} rows -> {'stdout' if to_stdout else target}", err=to_stdout)
