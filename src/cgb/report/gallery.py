"""Episode pictures for reports: what the agent remembered, looked at and boxed.

Images are re-created from what the results store keeps (trajectory poses,
trace frame keys, boxes) and the benchmark on disk: observations are
re-rendered from the current scan at thumbnail size, memory frames are read
from the memory store. Nothing here is needed to score a run.
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, ImageDraw

from cgb.frame import Frame
from cgb.geometry import Box3D, Intrinsics, Pose
from cgb.render import Renderer
from cgb.run.worker_cache import WorkerCache

#: Box edges as pairs of corner indices (corner bit i = max along axis i).
BOX_EDGES = [(a, b) for a in range(8) for b in range(8) if a < b and bin(a ^ b).count("1") == 1]
GT_COLOUR = (40, 200, 60)
PRED_COLOUR = (230, 40, 40)


@dataclass
class EpisodePictures:
    """Pictures and facts of one result row."""

    sample_id: str
    method: str
    query: str
    iou: float
    status: str
    memory_image: Image.Image | None = None
    """The memory frame the method retrieved (anchor or target), if it did."""
    observations: list[Image.Image] = field(default_factory=list)
    """Thumbnails of the observations, in order (evenly subsampled when many)."""
    n_observations: int = 0
    final_view: Image.Image | None = None
    """The target view (or last observation) with predicted (red) and ground-truth (green) boxes."""
    trajectory: list[Pose] = field(default_factory=list)


def png_bytes(image: Image.Image) -> bytes:
    buf = io.BytesIO()
    image.save(buf, format="PNG", optimize=False)
    return buf.getvalue()


def draw_box(image: Image.Image, box: Box3D, pose: Pose, intr: Intrinsics, colour: tuple[int, int, int],
             width: int = 2) -> None:
    """Draw the 12 edges of ``box`` seen from ``pose`` (edges behind the camera are skipped)."""
    uv, z = intr.project(box.corners(), pose)
    sx, sy = image.width / intr.width, image.height / intr.height
    d = ImageDraw.Draw(image)
    for a, b in BOX_EDGES:
        if z[a] <= 0.05 or z[b] <= 0.05:
            continue
        d.line([(uv[a, 0] * sx, uv[a, 1] * sy), (uv[b, 0] * sx, uv[b, 1] * sy)], fill=colour, width=width)


def _frame_image(frame: Frame, size: tuple[int, int]) -> Image.Image:
    return Image.fromarray(frame.rgb).resize(size, Image.BILINEAR)


def _key_index(key: str | None, scan: str) -> int | None:
    if not key or "/" not in key:
        return None
    s, _, i = key.rpartition("/")
    return int(i) if s == scan and i.lstrip("-").isdigit() else None


def _retrieved_memory_key(events: list[dict[str, Any]]) -> str | None:
    for e in events:
        if e.get("module") == "retrieval":
            for k in ("target_frame", "anchor_frame"):
                if e.get(k):
                    return e[k]
    for e in events:
        if e.get("module") == "image_selection" and e.get("frame"):
            return e["frame"]
    return None


def _target_key(events: list[dict[str, Any]]) -> str | None:
    for e in reversed(events):
        if e.get("module") in ("target_image", "image_selection") and e.get("frame"):
            return e["frame"]
    return None


def episode(row: dict[str, Any], bench: Path, *, thumb: tuple[int, int] = (160, 120),
            final: tuple[int, int] = (480, 360), max_thumbs: int = 24, cache: Any = None) -> EpisodePictures:
    """Pictures of one result row (re-rendered at small sizes); ``cache`` shares scenes between rows."""
    cache = cache or WorkerCache()
    trace = row.get("trace") or {}
    events = trace.get("events", []) if isinstance(trace, dict) else []
    poses = [Pose.from_matrix(m) for m in (row.get("trajectory") or [])]
    ep = EpisodePictures(
        sample_id=row["sample_id"], method=row["method"], query=row.get("utterance", ""),
        iou=float(row.get("iou") or 0.0), status=row.get("status", ""), trajectory=poses,
        n_observations=max(0, len(poses) - 1),
    )
    cur, prev = row.get("current_scan", ""), row.get("previous_scan", "")
    mem_idx = _key_index(_retrieved_memory_key(events), prev)
    store = cache.store(str(bench), prev, required=False)
    if store is not None and mem_idx is not None and 0 <= mem_idx < len(store):
        ep.memory_image = _frame_image(store[mem_idx], thumb)
    obs = poses[1:]
    root = cache.scene_root(str(bench))
    scan = cache.scene(root, row["scene_id"]).scan(cur)
    base = Intrinsics.scannet()
    if obs:
        picks = np.unique(np.linspace(0, len(obs) - 1, min(max_thumbs, len(obs))).round().astype(int))
        r = Renderer(scan, base.scaled(*thumb))
        ep.observations = [Image.fromarray(r.render(obs[i]).rgb) for i in picks]
    target_i = _key_index(_target_key(events), cur)
    view_pose = obs[target_i] if target_i is not None and target_i < len(obs) else (obs[-1] if obs else None)
    if view_pose is None and store is not None and mem_idx is not None:
        view_pose = store.poses[mem_idx]
    if view_pose is not None:
        intr = base.scaled(*final)
        img = Image.fromarray(Renderer(scan, intr).render(view_pose).rgb)
        if row.get("gt_box"):
            draw_box(img, Box3D.from_list(row["gt_box"]), view_pose, intr, GT_COLOUR, 3)
        if row.get("pred_box"):
            draw_box(img, Box3D.from_list(row["pred_box"]), view_pose, intr, PRED_COLOUR, 3)
        ep.final_view = img
    return ep
