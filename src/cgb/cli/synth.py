"""``cgb synth``: generate synthetic changing rooms as a 3RScan-layout root."""

from __future__ import annotations

from pathlib import Path

import typer

from cgb.cli._common import at_least, check_out_dir, choice, fail, one_of_old_new, print_json


def print_summary(summary: dict, root: Path | None = None) -> None:
    """Rich tables of ``cgb.scenes.synthetic.generator.summarize``: overview, categories, changes."""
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
    t = Table(title=f"changes per rescan (vs its reference, as annotated; realism {summary.get('realism', '?')})",
              title_justify="left")
    for name in ("rescan", "static", "moved", "removed", "added", "geometry disagrees"):
        t.add_column(name, justify="left" if name == "rescan" else "right")
    for ch in summary["changes"]:
        t.add_row(ch["rescan"], str(ch["static"]), str(ch["moved"]), str(ch["removed"]), str(ch["added"]),
                  str(ch.get("geometry_disagrees", 0)))
    con.print(t)


def _key_value(text: str) -> tuple[str, str]:
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise ValueError(f"expected key=value, got {text!r}")
    return key.strip(), value


def register(app: typer.Typer) -> None:
    @app.command("synth")
    def synth_cmd(
        out: Path = typer.Option(None, "--out", "-o", help="Root folder to write (3RScan layout)."),
        scenes: int = typer.Option(8, "--scenes", help="Number of scenes (rooms), >= 1."),
        seed: int = typer.Option(0, "--seed", help="Random seed (>= 0); same seed, same files."),
        mesh_detail: int = typer.Option(None, "--mesh-detail",
                                        help="Mesh detail, >= 1 (default 1: ~10-25k triangles per room)."),
        detail_old: int = typer.Option(None, "--detail", hidden=True, help="Old spelling of --mesh-detail."),
        rescans: int = typer.Option(None, "--rescans", help="Rescans per scene, 0-9 (default 1-3)."),
        kind: list[str] = typer.Option(None, "--kind", help="Room kinds to cycle through (default all): "
                                       "bedroom | 'living room' | office | kitchen | 'dining room' (repeatable)."),
        realism: str = typer.Option("scan", "--realism", help="How each scan reconstructs the room: "
                                    "scan (default: its own noise, holes, colour, registration error and "
                                    "unannotated nudges, like a real rescan) | clean (exact copies of "
                                    "unchanged objects, for ablations)."),
        realism_option: list[str] = typer.Option(
            [], "--realism-option", "-R", help="A scan-model parameter key=value or key=lo,hi (repeatable); "
            "`cgb synth --realism-options` lists them with their ranges."),
        list_options: bool = typer.Option(False, "--realism-options", help="List the scan model's parameters "
                                          "and exit."),
        json_out: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
        quiet: bool = typer.Option(False, "--quiet", "-q", help="Write the files; print no summary."),
    ) -> None:
        """Generate furnished rooms with rescans (moved, removed, added objects) and print a summary."""
        from cgb.scenes.synthetic.generator import generate_scenes, summarize
        from cgb.scenes.synthetic.realism import REALISM_LEVELS, option_help, scan_model
        from cgb.scenes.synthetic.rooms import KINDS

        if list_options:
            typer.echo("scan-model parameters (--realism-option KEY=VALUE), with their `scan` values; "
                       "docs/benchmark-construction.md says where each range comes from:")
            for line in option_help().splitlines():
                typer.echo(f"  {line}")
            return
        if out is None:
            fail("--out is required: the root folder to write")
        choice("--realism", realism, REALISM_LEVELS)
        try:
            model = scan_model(realism, dict(_key_value(o) for o in realism_option))
        except ValueError as e:
            fail(f"--realism-option: {e}")
        detail = one_of_old_new("--detail", detail_old, "--mesh-detail", mesh_detail) or 1
        at_least("--scenes", scenes, 1)
        at_least("--seed", seed, 0)
        at_least("--mesh-detail", detail, 1)
        at_least("--rescans", rescans, 0)
        if rescans is not None and rescans > 9:
            fail(f"--rescans must be <= 9, got {rescans}")
        bad = [k for k in kind or [] if k not in KINDS]
        if bad:
            fail(f"--kind: unknown room kind(s) {', '.join(bad)}; choose from {' | '.join(KINDS)}")
        check_out_dir(out)
        from cgb.scenes.rscan.writer import write_root

        histories = generate_scenes(scenes, seed, detail=detail, n_rescans=rescans, kinds=kind or None,
                                    realism=model)
        write_root(out, histories)
        summary = summarize(histories)
        if json_out:
            print_json({"root": str(out), **summary})
        elif not quiet:
            print_summary(summary, out)
