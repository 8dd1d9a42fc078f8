"""``cgb memory``: render a scan's memory frames along a scanning trajectory."""

from __future__ import annotations

import time
from pathlib import Path

import typer

from cgb.cli._common import fail, print_json


def register(app: typer.Typer) -> None:
    @app.command("memory")
    def memory_cmd(
        root: Path = typer.Argument(..., help="Scene root in 3RScan layout (real or synthetic)."),
        scan: str = typer.Argument(..., help="Scan id."),
        out: Path = typer.Option(..., "--out", help="Memory folder to write (resumable)."),
        seed: int = typer.Option(0, "--seed", help="Trajectory seed (scans without a recorded sequence)."),
        width: int = typer.Option(1296, "--width", min=8, help="Image width (ScanNet camera scaled)."),
        height: int = typer.Option(968, "--height", min=8, help="Image height."),
        mode: str = typer.Option("rendered", "--mode", help="rendered | real (3RScan sequence images)."),
        quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
    ) -> None:
        """Write frame-XXXXXX.{color.jpg,depth.png,instance.png,pose.txt}, intrinsics.txt and index.json."""
        from cgb.benchmark.memory import MODES, trajectory_for, write_memory
        from cgb.cli.render import find_scan
        from cgb.geometry import Intrinsics

        if mode not in MODES:
            fail(f"--mode must be one of {list(MODES)}, got {mode!r}")
        try:
            s = find_scan(root, scan)
        except (KeyError, ValueError, OSError) as e:
            fail(str(e).strip("'\""))
        if mode == "real" and s.sequence_dir is None:
            fail(f"scan {scan} has no sequence/ folder; --mode real needs the scan's own images")
        t0 = time.perf_counter()
        try:
            poses = [] if mode == "real" else trajectory_for(s, seed)
            index = write_memory(s, out, poses, Intrinsics.scannet().scaled(width, height),
                                 progress=not quiet, mode=mode)
        except ValueError as e:
            fail(str(e))
        print_json({"out": str(out), "scan": scan, "mode": mode, "frames": index.count,
                    "seconds": round(time.perf_counter() - t0, 2)})
