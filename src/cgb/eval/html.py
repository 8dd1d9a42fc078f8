"""``cgb report --html``: one self-contained HTML page (every image embedded).

The page holds the tables (Table 1 layout, per relation, per change status,
module success when available), the accuracy-vs-cost plot, per-relation bars
and a gallery of episodes: the query, the memory frame the method retrieved,
its observations in order, a top-down map of its trajectory and the predicted
(red) vs ground-truth (green) box drawn on the final view.
"""

from __future__ import annotations

import base64
import html
import json
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from cgb.eval.report import compact
from cgb.eval.types import RunData, RunSummary, Table

CSS = """
body{font-family:system-ui,sans-serif;margin:2em auto;max-width:1200px;color:#222}
h1{font-size:1.6em}h2{margin-top:2em;border-bottom:1px solid #ccc}
table{border-collapse:collapse;margin:1em 0;font-size:.9em}
th,td{border:1px solid #ccc;padding:.3em .6em;text-align:right}th{background:#f3f3f3}
td:first-child,th:first-child{text-align:left}
.ep{border:1px solid #ddd;border-radius:6px;padding:1em;margin:1em 0}
.thumbs img{width:120px;margin:2px;border:1px solid #ccc}
.row{display:flex;gap:1em;flex-wrap:wrap;align-items:flex-start}
.row figure{margin:0}.ok{color:#187a2f}.bad{color:#b3261e}figcaption{font-size:.8em;color:#555}
"""


#: After load, the page records how many of its images decoded (read by tests in headless Chromium).
CHECK_JS = (
    "window.addEventListener('load',function(){var im=document.images,n=0;"
    "for(var i=0;i<im.length;i++){if(im[i].complete&&im[i].naturalWidth>0)n++;}"
    "document.body.setAttribute('data-images',im.length);document.body.setAttribute('data-decoded',n);});"
)


def data_uri(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def img_tag(png: bytes, alt: str, width: int | None = None) -> str:
    w = f' width="{width}"' if width else ""
    return f'<img src="{data_uri(png)}" alt="{html.escape(alt)}"{w}>'


def table_html(t: Table) -> str:
    t = compact(t)
    head = "".join(f"<th>{html.escape(c)}</th>" for c in t.columns)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(t.cell(i, v))}</td>" for i, v in enumerate(r)) + "</tr>" for r in t.rows
    )
    return f"<h3>{html.escape(t.title)}</h3><table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _queries(bench: Path) -> dict[str, str]:
    path = Path(bench) / "samples.jsonl"
    out: dict[str, str] = {}
    if path.is_file():
        for line in path.read_text().splitlines():
            if line.strip():
                d = json.loads(line)
                out[d["sample_id"]] = d.get("utterance", "")
    return out


def pick_episodes(run: RunData, count: int) -> list[dict[str, Any]]:
    """Up to ``count`` rows: successes and failures alternately, finished rows first."""
    rows = [r for r in run.rows if r.get("status") == "ok"]
    good = [r for r in rows if (r.get("iou") or 0) >= 0.25]
    bad = [r for r in rows if (r.get("iou") or 0) < 0.25]
    out: list[dict[str, Any]] = []
    while len(out) < count and (good or bad):
        for src in (good, bad):
            if src and len(out) < count:
                out.append(src.pop(0))
    return out


def episode_html(row: dict[str, Any], bench: Path, workdir: Path) -> str:
    from cgb.eval import gallery
    from cgb.eval.plots import plot_topdown
    from cgb.eval.worker_cache import WorkerCache

    ep = gallery.episode(row, bench)
    iou = ep.iou
    verdict = "ok" if iou >= 0.25 else "bad"
    parts = [
        f'<div class="ep"><h3>{html.escape(ep.method)} · {html.escape(ep.sample_id)} · '
        f'<span class="{verdict}">IoU {iou:.2f}</span></h3>',
        f"<p><b>Query:</b> {html.escape(ep.query)} — {ep.n_observations} observations</p>",
        '<div class="row">',
    ]
    if ep.memory_image is not None:
        parts.append(f"<figure>{img_tag(gallery.png_bytes(ep.memory_image), 'memory frame')}"
                     "<figcaption>retrieved memory frame</figcaption></figure>")
    if ep.final_view is not None:
        parts.append(f"<figure>{img_tag(gallery.png_bytes(ep.final_view), 'final view', 480)}"
                     "<figcaption>final view: prediction red, ground truth green</figcaption></figure>")
    try:
        cache = WorkerCache()
        scan = cache.scene(cache.scene_root(str(bench)), row["scene_id"]).scan(row["current_scan"])
        maps = workdir / "maps"
        maps.mkdir(parents=True, exist_ok=True)
        name = f"{row['method']}_{row['sample_id']}.png".replace("/", "_")
        map_path = maps / name if (maps / name).is_file() else plot_topdown(scan, row, maps / name)
        parts.append(f"<figure>{img_tag(map_path.read_bytes(), 'top-down map', 360)}"
                     "<figcaption>top-down map of the trajectory</figcaption></figure>")
    except Exception as e:  # a map is a nicety; say why it is missing
        parts.append(f"<p>(no map: {html.escape(str(e))})</p>")
    parts.append("</div>")
    if ep.observations:
        thumbs = "".join(img_tag(gallery.png_bytes(im), f"observation {i}") for i, im in enumerate(ep.observations))
        parts.append(f'<p>Observations in order:</p><div class="thumbs">{thumbs}</div>')
    parts.append("</div>")
    return "".join(parts)


def write_html(
    items: Sequence[RunSummary], runs: Sequence[RunData], out: Path, tables: Sequence[Table],
    *, plots: dict[str, Path] | None = None, episodes: int = 4, title: str = "ChangingGrounding report",
) -> Path:
    """Write ``out/index.html``; returns its path."""
    out.mkdir(parents=True, exist_ok=True)
    body = [f"<h1>{html.escape(title)}</h1>"]
    methods = ", ".join(sorted({f"{it.method} ({it.perception})" for it in items}))
    body.append(f"<p>Runs: {len(runs)}. Methods and perception: {html.escape(methods)}.</p>")
    body.append("<h2>Tables</h2>" + "".join(table_html(t) for t in tables))
    if plots:
        body.append("<h2>Plots</h2>")
        for name, path in plots.items():
            if Path(path).is_file():
                body.append(f"<figure>{img_tag(Path(path).read_bytes(), name, 560)}<figcaption>{html.escape(name)}"
                            "</figcaption></figure>")
    body.append("<h2>Episodes</h2>")
    for run in runs:
        bench = run.config.get("bench")
        if not bench:
            continue
        queries = _queries(Path(bench))
        for row in pick_episodes(run, episodes):
            row = {**row, "utterance": queries.get(row["sample_id"], "")}
            try:
                body.append(episode_html(row, Path(bench), out))
            except Exception as e:
                warnings.warn(f"episode {row['sample_id']}: {e}", stacklevel=2)
                body.append(f"<p>(episode {html.escape(row['sample_id'])} could not be drawn: {html.escape(str(e))})</p>")
    page = (f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{CSS}</style></head><body>{''.join(body)}<script>{CHECK_JS}</script></body></html>")
    path = out / "index.html"
    tmp = path.with_suffix(".tmp")
    tmp.write_text(page)
    tmp.replace(path)
    return path
