"""``cgb synth``: generate synthetic changing rooms as a 3RScan-layout root."""

from __future__ import annotations

from pathlib import Path

import typer

from cgb.cli._common import check_out_dir, fail, print_json


def print_summary(summary: dict, root: Path | None = None) -> None:
    """Rich tables of ``cgb.scenes.synthetic.summarize``: overview, categories, changes."""
    from rich.console import Console
    from rich.table import Table

    con = Console()
    where = f"[bold]{root}[/]: " if root is not None else ""
    tri = summary["triangles_per_scan"]
    con.print(f"{where}{summary['scenes']} scenes, {summary['scans']} scans, {summary['objects']} objects in "
              f"the reference scans, {len(summary['categories'])} categories, "
              f"{tri['mean']:.0f} triangles per scan (max {tri['max']})")
    t = Table(title="room kinds", title_justify="left")
    t.add_column("kind")
    t.add_column("scenes", justify="right")
    for k, v in summary["kinds"].items():
        t.add_row(k, str(v))
    con.print(t)
    t = Table(title="objects per category (reference scans)", title_justify="left")
    for name, just in (("category", "left"), ("objects", "right")) * 3:
        t.add_column(name, justify=just)
    items = list(summary["categories"].items())
    rows = -(-len(items) // 3)
    for r in range(rows):
        cells: list[str] = []
        for c in range(3):
            k = r + c * rows
            cells += [items[k][0], str(items[k][1])] if k < len(items) else ["", ""]
        t.add_row(*cells)
    con.print(t)
    t = Table(title="changes per rescan (vs its reference)", title_justify="left")
    for name in ("rescan", "static", "moved", "removed", "added"):
        t.add_column(name, justify="left" if name == "rescan" else "right")
    for ch in summary["changes"]:
        t.add_row(ch["rescan"], str(ch["static"]), str(ch["moved"]), str(ch["removed"]), str(ch["added"]))
    con.print(t)


def register(app: typer.Typer) -> None:
    @app.command("synth")
    def synth_cmd(
        out: Path = typer.Option(..., "--out", help="Root folder to write (3RScan layout)."),
        scenes: int = typer.Option(8, "--scenes", min=1, help="Number of scenes (rooms)."),
        seed: int = typer.Option(0, "--seed", help="Random seed; same seed, same files."),
        detail: int = typer.Option(1, "--detail", min=1, help="Mesh detail (1: ~10-25k triangles per room)."),
        rescans: int = typer.Option(None, "--rescans", min=0, max=9, help="Rescans per scene (default 1-3)."),
        kind: list[str] = typer.Option(None, "--kind", help="Room kinds to cycle through (default all)."),
        json_out: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
    ) -> None:
        """Generate furnished rooms with rescans (moved, removed, added objects) and print a summary."""
        from cgb.scenes.synthetic.generator import generate_scenes, summarize
        from cgb.scenes.synthetic.rooms import KINDS

        bad = [k for k in kind or [] if k not in KINDS]
        if bad:
            fail(f"unknown room kind(s) {bad}; choose from {list(KINDS)}")
        check_out_dir(out)
        from cgb.scenes.rscan.writer import write_root

        histories = generate_scenes(scenes, seed, detail=detail, n_rescans=rescans, kinds=kind or None)
        write_root(out, histories)
        summary = summarize(histories)
        if json_out:
            print_json({"root": str(out), **summary})
        else:
            print_summary(summary, out)
