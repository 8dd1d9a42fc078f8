"""``cgb demo``: the end-to-end demonstration (``make demo``).

For now it generates the fixed synthetic demo root (reused when complete) and
prints its summary; later stages of the pipeline extend it.
"""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    @app.command("demo")
    def demo_cmd(
        out: Path = typer.Option(Path("out/demo"), "--out", help="Folder of the demo outputs."),
        quick: bool = typer.Option(False, "--quick", help="A smaller demo (3 scenes)."),
    ) -> None:
        """Generate the demo scenes (synthetic changing rooms) and summarise them."""
        from cgb.cli.synth import print_summary
        from cgb.scenes import load_root
        from cgb.scenes.synthetic import demo_root, summarize

        root = demo_root(out / "scenes", n_scenes=3 if quick else 8)
        print_summary(summarize(load_root(root)), root)
