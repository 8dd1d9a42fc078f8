"""``cgb render``: one RGB / depth / instance view of a scan, side by side, as a PNG."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import typer

from cgb.cli._common import error_text, fail, image_side, not_stdout, png_path, print_json


def find_scan(root: Path, scan_id: str):
    """The scan ``scan_id`` of a 3RScan-layout root, reading only its scene."""
    from cgb.scenes.rscan.reader import load_scene, scene_index

    for entry in scene_index(root):
        if scan_id == entry["reference"] or scan_id in entry["rescans"]:
            return load_scene(root, entry["reference"]).scan(scan_id)
    raise KeyError(f"{root}: no scan {scan_id!r} in 3RScan.json")


def read_pose_arg(path: Path):
    """A pose from a file: 16 numbers (4x4 row-major, whitespace) or a JSON 4x4 list."""
    from cgb.geometry import Pose

    text = path.read_text(encoding="utf-8")
    try:
        values = np.array(json.loads(text), dtype=np.float64) if text.lstrip().startswith("[") else \
            np.array(text.split(), dtype=np.float64)
    except ValueError as e:
        raise ValueError(f"{path}: expected 16 numbers ({e})") from e
    if values.size != 16:
        raise ValueError(f"{path}: expected 16 numbers, got {values.size}")
    return Pose.from_matrix(values.reshape(4, 4))


def id_colors(ids: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8: a stable pseudo-random colour per id, black for 0."""
    h = (ids.astype(np.uint64) * np.uint64(2654435761)) & np.uint64(0xFFFFFF)
    rgb = np.stack([(h >> np.uint64(s)) & np.uint64(255) for s in (16, 8, 0)], axis=-1).astype(np.uint8)
    rgb = (rgb // 2 + 100).astype(np.uint8)  # keep colours away from black
    rgb[ids == 0] = 0
    return rgb


def depth_colors(depth: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 turbo colour map of depth (near blue, far red), black for no hit."""
    from matplotlib import colormaps

    hit = depth > 0
    out = np.zeros((*depth.shape, 3), np.uint8)
    if hit.any():
        lo, hi = float(depth[hit].min()), float(depth[hit].max())
        t = (depth - lo) / max(hi - lo, 1e-6)
        out = (colormaps["turbo"](np.clip(t, 0, 1))[..., :3] * 255).astype(np.uint8)
        out[~hit] = 0
    return out


def side_by_side(frame) -> np.ndarray:
    """Colour | depth | instances of a ``Frame`` in one (H, 3W, 3) image."""
    return np.concatenate([frame.rgb, depth_colors(frame.depth), id_colors(frame.truth)], axis=1)


def register(app: typer.Typer) -> None:
    @app.command("render")
    def render_cmd(
        root: Path = typer.Argument(..., help="Scene root in 3RScan layout (real or synthetic)."),
        scan: str = typer.Argument(..., help="Scan id."),
        pose: Path = typer.Option(None, "--pose", help="Pose file: 4x4 camera-to-world in T_s (16 numbers)."),
        start: bool = typer.Option(False, "--start", help="The robot's start pose (0, 0, 1.4) looking along +y."),
        out: Path = typer.Option(Path("render.png"), "--out", "-o", help="PNG to write (name ending in .png)."),
        width: int = typer.Option(640, "--width", help="Image width, 8-8192 (ScanNet camera scaled)."),
        height: int = typer.Option(480, "--height", help="Image height, 8-8192."),
        quiet: bool = typer.Option(False, "--quiet", "-q", help="Write the PNG; print no JSON summary."),
    ) -> None:
        """Render a scan from a pose and write colour, depth and instances side by side."""
        from PIL import Image

        from cgb.geometry import Intrinsics, pose_from_yaw_pitch
        from cgb.render import Renderer

        not_stdout("--out", out, "a PNG image", "a file name ending in .png")
        png_path("--out", out)
        image_side("--width", width)
        image_side("--height", height)
        if out.is_dir():
            fail(f"--out {out}: is a folder; give a file name ending in .png")
        if pose is not None and start:
            fail("give either --pose or --start, not both")
        try:
            s = find_scan(root, scan)
            p = read_pose_arg(pose) if pose is not None else pose_from_yaw_pitch((0, 0, 1.4), math.pi / 2, 0.0)
        except (KeyError, ValueError, OSError) as e:
            fail(error_text(e))
        k = Intrinsics.scannet().scaled(width, height)
        frame = Renderer(s, k).render(p)
        out.parent.mkdir(parents=True, exist_ok=True)
        Image.fromarray(side_by_side(frame)).save(out)
        hit = frame.depth > 0
        if quiet:
            return
        print_json({
            "out": str(out), "scan": scan, "pose": p.to_list(), "size": [width, height],
            "hit_fraction": float(hit.mean()),
            "depth_range": [float(frame.depth[hit].min()), float(frame.depth[hit].max())] if hit.any() else None,
            "visible_objects": sorted(int(i) for i in np.unique(frame.truth) if i),
        })
