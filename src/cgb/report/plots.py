"""PNG plots for reports (matplotlib, Agg): accuracy vs cost, per-relation bars, top-down maps."""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cgb.benchmark.record import RELATIONS
from cgb.run.worker_cache import WorkerCache
from cgb.scenes.errors import atomic_open

if TYPE_CHECKING:
    from cgb.report.types import RunData, RunSummary
    from cgb.scenes.model import Scan


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt: Any, fig: Any, path: Path) -> None:
    """Write ``fig`` to ``path`` (format by its suffix, else PNG) atomically, and close it either way.

    Written through ``atomic_open``, as every other writer of the package: a
    failed write (disk full, no permission, a file where the folder should
    be) is an ``OSError`` naming ``path`` (one line, through the CLI's
    ``one_line_os_errors``), and leaves neither a partial file nor a temp file.
    """
    path = Path(path)
    try:
        with atomic_open(path, "wb") as f:
            fig.savefig(f, format=path.suffix[1:].lower() or None)
    finally:
        plt.close(fig)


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
    _save(plt, fig, path)
    return path


def wilson(hits: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95% Wilson score interval of a proportion ``hits / n`` (fractions; (0, 0) when n = 0)."""
    if n <= 0:
        return 0.0, 0.0
    p = hits / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return max(0.0, c - h), min(1.0, c + h)


def plot_relation_bars(items: Sequence[RunSummary], path: Path) -> Path:
    """Grouped bars of Acc@0.25 per relation with 95% Wilson intervals; n under each relation."""
    plt = _plt()
    rels = [r for r in RELATIONS if any(r in it.summary.by_relation for it in items)]
    fig, ax = plt.subplots(figsize=(max(6, 1.3 * len(rels) + 2), 4.8), dpi=100)
    width = 0.8 / max(1, len(items))
    x = np.arange(len(rels))
    for k, it in enumerate(items):
        accs = [it.summary.by_relation.get(r) for r in rels]
        vals = [100 * a.acc25 if a else 0.0 for a in accs]
        ci = [wilson(a.hits25, a.n) if a else (0.0, 0.0) for a in accs]
        err = np.array([[v - 100 * lo for v, (lo, _) in zip(vals, ci, strict=True)],
                        [100 * hi - v for v, (_, hi) in zip(vals, ci, strict=True)]])
        ax.bar(x + k * width - 0.4 + width / 2, vals, width, yerr=err, capsize=2, label=it.label,
               error_kw={"lw": 0.8, "alpha": 0.7})
    ns = [sorted({it.summary.by_relation[r].n for it in items if r in it.summary.by_relation}) for r in rels]
    ticks = [f"{r}\nn={'/'.join(map(str, n))}" for r, n in zip(rels, ns, strict=True)]
    ax.set_xticks(x, ticks, fontsize=8)
    ax.set_ylabel("Acc@0.25 (%)")
    ax.set_ylim(0, 105)
    ax.set_title("Accuracy per relation (bars: 95% Wilson intervals; n = samples)")
    if items:
        ax.legend(fontsize=8)
    fig.tight_layout()
    _save(plt, fig, path)
    return path


def _rect(ax: Any, lo: np.ndarray, hi: np.ndarray, **kw: Any) -> None:
    from matplotlib.patches import Rectangle

    ax.add_patch(Rectangle((lo[0], lo[1]), hi[0] - lo[0], hi[1] - lo[1], **kw))


def place_labels(anchors: Sequence[tuple[float, float]], sizes: Sequence[tuple[float, float]],
                 *, step: float) -> list[tuple[float, float] | None]:
    """Greedy positions for labels of (width, height) near each anchor point, none overlapping.

    Tries the anchor itself, then rings of 8 offsets of ``step``, 2·step, ...; a label that
    finds no free place within 4 rings is dropped (None). Data coordinates throughout.
    """
    placed: list[tuple[float, float, float, float]] = []
    out: list[tuple[float, float] | None] = []
    dirs = [(0, 1), (0, -1), (1, 0), (-1, 0), (1, 1), (-1, 1), (1, -1), (-1, -1)]
    for (ax_, ay), (w, h) in zip(anchors, sizes, strict=True):
        spot = None
        for ring in range(5):
            for dx, dy in [(0, 0)] if ring == 0 else dirs:
                cx, cy = ax_ + dx * ring * step, ay + dy * ring * step
                box = (cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2)
                if all(box[2] <= b[0] or box[0] >= b[2] or box[3] <= b[1] or box[1] >= b[3] for b in placed):
                    spot = (cx, cy)
                    placed.append(box)
                    break
            if spot is not None:
                break
        out.append(spot)
    return out


ROLE_STYLE = {
    "target": {"ec": "green", "lw": 2.2},
    "anchor": {"ec": "tab:purple", "lw": 1.6},
    "distractor": {"ec": "tab:red", "lw": 1.0, "ls": ":"},
    "other": {"ec": "tab:blue", "lw": 0.5, "alpha": 0.5},
}


def plot_topdown(scan: Scan, row: dict[str, Any], path: Path, *, hfov_deg: float = 58.0,
                 sample: dict[str, Any] | None = None, previous: Scan | None = None,
                 title: str | None = None) -> Path:
    """Top-down map of S_c: the target now and in the previous scan S_p, anchors, distractors,
    the trajectory with frusta and the predicted box; labels placed so that they do not overlap."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 7), dpi=100)
    b = scan.room_bounds
    _rect(ax, b.min, b.max, fill=False, ec="0.3", lw=1.5)
    sample = sample or {}
    target = sample.get("target_id")
    roles = {int(i): "anchor" for i in sample.get("anchor_ids") or []}
    roles.update({int(i): "distractor" for i in sample.get("distractor_ids") or []})
    if target is not None:
        roles[int(target)] = "target"
    labels: list[tuple[str, tuple[float, float], str]] = []
    for oid, o in scan.objects.items():
        box = o.box
        if o.is_structure:
            if not {o.category, o.label} & {"floor", "ceiling"}:  # walls outline the room
                _rect(ax, box.min, box.max, fc="0.75", ec="0.5", lw=0.5)
            continue
        role = roles.get(int(oid), "other")
        _rect(ax, box.min, box.max, fc="none", **ROLE_STYLE[role])
        labels.append((o.category if role == "other" else f"{role}: {o.category}",
                       (float(box.center[0]), float(box.center[1])), role))
    if previous is not None and target is not None and int(target) in previous.objects:
        pb = previous.objects[int(target)].box
        _rect(ax, pb.min, pb.max, fill=False, ec="green", lw=1.5, ls="--", label="target in S_p")
        gt_now = scan.objects.get(int(target))
        if gt_now is not None and np.linalg.norm(gt_now.box.center[:2] - pb.center[:2]) > 0.05:
            ax.annotate("", xy=gt_now.box.center[:2], xytext=pb.center[:2],
                        arrowprops={"arrowstyle": "->", "color": "green", "lw": 1.2})
    if row.get("gt_box"):
        g = np.asarray(row["gt_box"], float)
        _rect(ax, g[:3] - g[3:] / 2, g[:3] + g[3:] / 2, fill=False, ec="green", lw=2.2, label="target now (S_c)")
    if row.get("pred_box"):
        p = np.asarray(row["pred_box"], float)
        _rect(ax, p[:3] - p[3:] / 2, p[:3] + p[3:] / 2, fill=False, ec="red", lw=2, ls="--",
              label="prediction")
    for role in ("anchor", "distractor"):
        if role in roles.values():
            ax.plot([], [], color=ROLE_STYLE[role]["ec"], lw=1.5, ls=ROLE_STYLE[role].get("ls", "-"), label=role)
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
    # Key objects first, so that they win the label places.
    order = sorted(labels, key=lambda t: ["target", "anchor", "distractor", "other"].index(t[2]))
    span = float(max(b.max[0] - b.min[0], b.max[1] - b.min[1], 1.0))
    char_w, line_h = span / 110, span / 45
    spots = place_labels([t[1] for t in order], [(char_w * len(t[0]) + char_w, line_h) for t in order],
                         step=line_h)
    colours = {"target": "green", "anchor": "tab:purple", "distractor": "tab:red", "other": "tab:blue"}
    for (text, _, role), spot in zip(order, spots, strict=True):
        if spot is not None:
            ax.text(*spot, text, fontsize=7 if role != "other" else 5, ha="center", va="center",
                    color=colours[role], alpha=1.0 if role != "other" else 0.7,
                    fontweight="bold" if role == "target" else "normal")
    iou = row.get("iou")
    ax.set_title(title or f"{row.get('sample_id')} [{row.get('method')}] IoU "
                 f"{'-' if iou is None else f'{iou:.2f}'}  C_a {row.get('actions', 0)}", fontsize=9)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    _save(plt, fig, path)
    return path


def sample_records(bench: str | Path) -> dict[str, dict[str, Any]]:
    """``BENCH/samples.jsonl`` as sample id -> record (empty when unreadable)."""
    import json

    out: dict[str, dict[str, Any]] = {}
    path = Path(bench) / "samples.jsonl"
    try:
        for line in path.read_text(encoding="utf-8").splitlines():
            if line.strip():
                d = json.loads(line)
                out[str(d.get("sample_id"))] = d
    except (OSError, ValueError):
        pass
    return out


def writing(e: BaseException, path: Path) -> bool:
    """True when ``e`` is the failure to write ``path`` or a file in the folder ``path``
    (``atomic_open`` names the file meant), not a failure to read what goes into it."""
    if not isinstance(e, OSError) or not isinstance(e.filename, str | Path):
        return False
    f, path = Path(e.filename), Path(path)
    return f == path or path in f.parents


def map_name(row: dict[str, Any]) -> str:
    """File name of a result row's map (a method given as ``module:Class`` or a path is flattened)."""
    return f"{row['method']}_{row['sample_id']}.png".replace("/", "_").replace(":", "_")


def episode_map(cache: Any, bench: str, row: dict[str, Any], path: Path,
                samples: dict[str, dict[str, Any]] | None = None) -> Path:
    """The change-aware map of one result row (its scene read through ``cache``)."""
    history = cache.scene(cache.scene_root(bench), row["scene_id"])
    scan = history.scan(row["current_scan"])
    previous = history.scan(row["previous_scan"]) if row.get("previous_scan") else None
    sample = (samples if samples is not None else sample_records(bench)).get(str(row["sample_id"]))
    return plot_topdown(scan, row, path, sample=sample, previous=previous)


def plot_maps(run: RunData, out: Path, *, count: int = 3,
              sample_ids: Sequence[str] | None = None) -> list[Path]:
    """Top-down maps for chosen rows of ``run`` (``sample_ids``, else the first ``count``)."""
    rows = run.rows
    rows = [r for r in rows if r["sample_id"] in set(sample_ids)] if sample_ids else rows[:count]
    bench = run.config.get("bench")
    if not rows or not bench:
        return []
    cache = WorkerCache()
    out.mkdir(parents=True, exist_ok=True)
    files = []
    samples = sample_records(bench)
    for r in rows:
        name = map_name(r)
        try:
            files.append(episode_map(cache, bench, r, out / name, samples))
        except Exception as e:  # the benchmark may not be readable where the report is made
            if writing(e, out / name):
                raise  # the map itself cannot be written (disk full, ...): not the scene's fault
            warnings.warn(f"map of {r['sample_id']}: cannot read its scene ({e})", stacklevel=2)
    return files
