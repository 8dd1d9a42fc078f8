"""``cgb memory``: render a scan's memory frames along a scanning trajectory."""

from __future__ import annotations

import time
from pathlib import Path

import typer

from cgb.cli._common import (
    at_least,
    choice,
    error_text,
    fail,
    image_side,
    not_stdout,
    one_of_old_new,
    print_json,
)


def register(app: typer.Typer) -> None:
    @app.command("memory")
    def memory_cmd(
        root: Path = typer.Argument(..., help="Scene root in 3RScan layout (real or synthetic)."),
        scan: str = typer.Argument(..., help="Scan id."),
        out: Path = typer.Option(..., "--out", "-o", help="Memory folder to write (resumable)."),
        seed: int = typer.Option(0, "--seed", help="Trajectory seed, >= 0 (scans without a recorded sequence)."),
        width: int = typer.Option(1296, "--width", help="Image width, 8-8192 (ScanNet camera scaled)."),
        height: int = typer.Option(968, "--height", help="Image height, 8-8192."),
        memory: str = typer.Option(None, "--memory", help="rendered | real (3RScan sequence images); "
                                   "default rendered."),
        mode_old: str = typer.Option(None, "--mode", hidden=True, help="Old spelling of --memory."),
        quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
    ) -> None:
        """Write frame-XXXXXX.{color.jpg,depth.png,instance.png,pose.txt}, intrinsics.txt and index.json."""
        from cgb.benchmark.trajectory import trajectory_for
        from cgb.cli.render import find_scan
        from cgb.geometry import Intrinsics
        from cgb.memory.index import MODES
        from cgb.memory.writer import write_memory

        not_stdout("--out", out, "a folder", "a folder name")
        mode = one_of_old_new("--mode", mode_old, "--memory", memory) or "rendered"
        choice("--memory", mode, list(MODES))
        at_least("--seed", seed, 0)
        image_side("--width", width)
        image_side("--height", height)
        try:
            s = find_scan(root, scan)
        except (KeyError, ValueError, OSError) as e:
            fail(error_text(e))
        if mode == "real" and s.sequence_dir is None:
            fail(f"scan {scan} has no sequence/ folder; --memory real needs the scan's own images")
        t0 = time.perf_counter()
        try:
            poses = [] if mode == "real" else trajectory_for(s, seed)
            index = write_memory(s, out, poses, Intrinsics.scannet().scaled(width, height),
                                 progress=not quiet, mode=mode)
        except ValueError as e:
            fail(str(e))
        print_json({"out": str(out), "scan": scan, "mode": mode, "frames": index.count,
                    "seconds": round(time.perf_counter() - t0, 2)})
