"""``cgb stats OUT``: counts of a built benchmark and a word-frequency figure."""

from __future__ import annotations

from pathlib import Path

import typer

from cgb.cli._common import check_out_dir, fail, print_json


def _print_tables(st: dict, quiet: bool = False) -> None:
    from rich.console import Console
    from rich.table import Table

    con = Console()
    d, s = st["descriptions"], st["samples"]
    con.print(f"[bold]{st['root']}[/]: {d['total']} descriptions over {d['scans']} scans "
              f"({d['scenes']} scenes); {s['total']} test samples")
    for key, title in (("relation", "relation"), ("coarse_type", "coarse type"), ("instance", "unique / multiple"),
                       ("target", "target"), ("anchor", "anchor")):
        t = Table(title=title, title_justify="left")
        t.add_column(title)
        t.add_column("descriptions", justify="right")
        t.add_column("samples", justify="right")
        keys = list(d.get(key, {})) + [k for k in s.get(key, {}) if k not in d.get(key, {})]
        for k in keys:
            t.add_row(k, str(d.get(key, {}).get(k, 0)), str(s.get(key, {}).get(k, 0)))
        con.print(t)
    if s.get("relation_instance"):
        t = Table(title="sample mix (paper: 60% unique)", title_justify="left")
        for col in ("relation", "unique", "multiple", "total"):
            t.add_column(col, justify="left" if col == "relation" else "right")
        for r, cell in s["relation_instance"].items():
            t.add_row(r, str(cell["unique"]), str(cell["multiple"]), str(cell["unique"] + cell["multiple"]))
        tu = sum(c["unique"] for c in s["relation_instance"].values())
        tm = sum(c["multiple"] for c in s["relation_instance"].values())
        t.add_row("all", str(tu), str(tm), str(tu + tm))
        con.print(t)
    t = Table(title="top target categories (descriptions)", title_justify="left")
    t.add_column("category")
    t.add_column("count", justify="right")
    for k, v in list(d["category"].items())[:20]:
        t.add_row(k, str(v))
    con.print(t)
    if "word_figure" in st and not quiet:
        con.print(f"word frequencies: {st['word_figure']}")


def register(app: typer.Typer) -> None:
    @app.command("stats")
    def stats_cmd(
        out: Path = typer.Argument(..., help="Benchmark root written by `cgb build`."),
        json_out: bool = typer.Option(False, "--json", help="Print the statistics as JSON."),
        figure: bool = typer.Option(True, "--figure/--no-figure", help="Write OUT/word_frequency.png."),
        top_words: int = typer.Option(30, "--top-words", help="Words in the figure (>= 1)."),
        quiet: bool = typer.Option(False, "--quiet", "-q", help="Tables only: no line about the figure file."),
    ) -> None:
        """Counts by relation, category, unique/multiple, changed/static target and anchor."""
        from cgb.benchmark.record import RecordError
        from cgb.benchmark.stats import benchmark_stats

        if top_words < 1:
            fail(f"--top-words must be >= 1, got {top_words}")
        if figure:
            check_out_dir(out, "OUT", "; pass --no-figure to print the counts only", create=False)
        try:
            st = benchmark_stats(out, figure=figure, top_words=top_words)
        except (FileNotFoundError, RecordError) as e:
            fail(str(e))
        if json_out:
            print_json(st)
        else:
            _print_tables(st, quiet)
