"""PNG plots for reports (matplotlib, Agg): accuracy vs cost, per-relation bars, top-down maps."""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cgb.benchmark.record import RELATIONS

if TYPE_CHECKING:
    from cgb.eval.types import RunData, RunSummary
    from cgb.scenes.model import Scan


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_accuracy_vs_cost(items: Sequence[RunSummary], path: Path) -> Path:
    """Acc@0.25 against mean C_m per sample (seconds), one point per method/perception."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4.5), dpi=100)
    for it in items:
        x = it.summary.cost.mean("total_s")
        y = 100 * it.summary.overall.acc25
        ax.scatter([x], [y], s=40)
        ax.annotate(f"{it.label}", (x, y), textcoords="offset points", xytext=(5, 4), fontsize=8)
    ax.set_xlabel("C_m per sample (s)")
    ax.set_ylabel("Acc@0.25 (%)")
    ax.set_title("Accuracy vs exploration cost")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_relation_bars(items: Sequence[RunSummary], path: Path) -> Path:
    """Grouped bars of Acc@0.25 per relation, one bar per method/perception."""
    plt = _plt()
    rels = [r for r in RELATIONS if any(r in it.summary.by_relation for it in items)]
    fig, ax = plt.subplots(figsize=(max(6, 1.2 * len(rels) + 2), 4.5), dpi=100)
    width = 0.8 / max(1, len(items))
    x = np.arange(len(rels))
    for k, it in enumerate(items):
        vals = [100 * it.summary.by_relation[r].acc25 if r in it.summary.by_relation else 0 for r in rels]
        ax.bar(x + k * width - 0.4 + width / 2, vals, width, label=it.label)
    ax.set_xticks(x, rels, rotation=20)
    ax.set_ylabel("Acc@0.25 (%)")
    ax.set_ylim(0, 100)
    ax.set_title("Accuracy per relation")
    if items:
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def _rect(ax: Any, lo: np.ndarray, hi: np.ndarray, **kw: Any) -> None:
    from matplotlib.patches import Rectangle

    ax.add_patch(Rectangle((lo[0], lo[1]), hi[0] - lo[0], hi[1] - lo[1], **kw))


def plot_topdown(scan: Scan, row: dict[str, Any], path: Path, *, hfov_deg: float = 58.0) -> Path:
    """Top-down map of S_c: structure, objects, the trajectory with frusta, predicted and GT boxes."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 7), dpi=100)
    b = scan.room_bounds
    _rect(ax, b.min, b.max, fill=False, ec="0.3", lw=1.5)
    for o in scan.objects.values():
        box = o.box
        if o.is_structure:
            if not {o.category, o.label} & {"floor", "ceiling"}:  # walls outline the room
                _rect(ax, box.min, box.max, fc="0.75", ec="0.5", lw=0.5)
            continue
        _rect(ax, box.min, box.max, fc="none", ec="tab:blue", lw=0.6, alpha=0.7)
        ax.text(box.center[0], box.center[1], o.category, fontsize=5, ha="center", va="center",
                color="tab:blue", alpha=0.8)
    if row.get("gt_box"):
        g = np.asarray(row["gt_box"], float)
        _rect(ax, g[:3] - g[3:] / 2, g[:3] + g[3:] / 2, fill=False, ec="green", lw=2, label="ground truth")
    if row.get("pred_box"):
        p = np.asarray(row["pred_box"], float)
        _rect(ax, p[:3] - p[3:] / 2, p[:3] + p[3:] / 2, fill=False, ec="red", lw=2, ls="--",
              label="prediction")
    traj = [np.asarray(m, float) for m in row.get("trajectory") or []]
    if traj:
        xy = np.array([m[:2, 3] for m in traj])
        ax.plot(xy[:, 0], xy[:, 1], "-", color="darkorange", lw=1, label="trajectory")
        ax.plot(xy[0, 0], xy[0, 1], "k*", ms=10, label="start")
        half = math.radians(hfov_deg) / 2
        for m in traj[1:]:
            f = m[:3, 2]
            yaw = math.atan2(f[1], f[0])
            c = m[:2, 3]
            ln = 0.35 * max(0.2, math.hypot(f[0], f[1]))
            pts = [c, c + ln * np.array([math.cos(yaw - half), math.sin(yaw - half)]),
                   c + ln * np.array([math.cos(yaw + half), math.sin(yaw + half)])]
            ax.fill(*zip(*pts, strict=True), color="darkorange", alpha=0.15, lw=0)
    iou = row.get("iou")
    ax.set_title(f"{row.get('sample_id')} [{row.get('method')}] IoU "
                 f"{'-' if iou is None else f'{iou:.2f}'}  C_a {row.get('actions', 0)}", fontsize=9)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_maps(run: RunData, out: Path, *, count: int = 3,
              sample_ids: Sequence[str] | None = None) -> list[Path]:
    """Top-down maps for chosen rows of ``run`` (``sample_ids``, else the first ``count``)."""
    from cgb.eval.worker_cache import WorkerCache

    rows = run.rows
    rows = [r for r in rows if r["sample_id"] in set(sample_ids)] if sample_ids else rows[:count]
    bench = run.config.get("bench")
    if not rows or not bench:
        return []
    cache = WorkerCache()
    out.mkdir(parents=True, exist_ok=True)
    files = []
    for r in rows:
        try:
            scene = cache.scene(cache.scene_root(bench), r["scene_id"])
            scan = scene.scan(r["current_scan"])
        except Exception as e:  # the benchmark may not be readable where the report is made
            warnings.warn(f"map of {r['sample_id']}: cannot read its scene ({e})", stacklevel=2)
            continue
        name = f"{r['method']}_{r['sample_id']}.png".replace("/", "_")
        files.append(plot_topdown(scan, r, out / name))
    return files
