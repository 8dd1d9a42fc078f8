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

from cgb.report import gallery
from cgb.report.display import BEST, display, legend_lines
from cgb.report.plots import episode_map, map_name, sample_records, writing
from cgb.report.types import RunData, RunSummary, Table
from cgb.run.provenance import mixed_benchmarks, report_provenance
from cgb.run.worker_cache import WorkerCache
from cgb.scenes.errors import atomic_write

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
.side{display:flex;gap:1em;overflow-x:auto;align-items:flex-start}.method{flex:0 0 380px}
.method figure{margin:.3em 0}.legend{font-size:.8em;color:#444;margin-top:0}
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


def table_html(t: Table, *, perception: bool = False) -> str:
    """The display tables of ``t`` with their legends; best values in bold."""
    parts = []
    for d in display(t, perception=perception):
        head = "".join(f"<th>{html.escape(c).replace(chr(10), '<br>')}</th>" for c in d.columns)

        def cell(text: str) -> str:
            esc = html.escape(text)
            return f"<td><b>{esc}</b></td>" if BEST in text else f"<td>{esc}</td>"

        body = "".join("<tr>" + "".join(cell(d.cell(i, v)) for i, v in enumerate(r)) + "</tr>" for r in d.rows)
        legend = "".join(f"<li>{html.escape(line)}</li>" for line in legend_lines(d))
        parts.append(f"<h3>{html.escape(d.title)}</h3><table><thead><tr>{head}</tr></thead>"
                     f"<tbody>{body}</tbody></table><ul class='legend'>{legend}</ul>")
    return "".join(parts)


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


def method_html(row: dict[str, Any], bench: Path, workdir: Path, label: str, cache: Any,
                samples: dict[str, dict[str, Any]]) -> str:
    """One method's episode of a sample: IoU and cost, change-aware map, final view, observations."""
    ep = gallery.episode(row, bench, cache=cache)
    verdict = "ok" if ep.iou >= 0.25 else "bad"
    parts = [f'<div class="method"><h4>{html.escape(label)} · <span class="{verdict}">IoU {ep.iou:.2f}</span>'
             f" · C_a {ep.n_observations}</h4>"]
    path = workdir / "maps" / map_name(row)
    try:
        path = path if path.is_file() else episode_map(cache, str(bench), row, path, samples)
        parts.append(f"<figure>{img_tag(path.read_bytes(), 'top-down map', 360)}<figcaption>target now (green), "
                     "in S_p (dashed green), anchors (purple), distractors (red), prediction (red dashed)"
                     "</figcaption></figure>")
    except Exception as e:  # a map is a nicety; say why it is missing (its scene is not readable here)
        if writing(e, path):
            raise  # but a map that cannot be written (disk full) is the report's failure, named
        parts.append(f"<p>(no map: {html.escape(str(e))})</p>")
    if ep.final_view is not None:
        parts.append(f"<figure>{img_tag(gallery.png_bytes(ep.final_view), 'final view', 360)}"
                     "<figcaption>final view: prediction red, ground truth green</figcaption></figure>")
    if ep.memory_image is not None:
        parts.append(f"<figure>{img_tag(gallery.png_bytes(ep.memory_image), 'memory frame', 240)}"
                     "<figcaption>retrieved memory frame</figcaption></figure>")
    if ep.observations:
        thumbs = "".join(img_tag(gallery.png_bytes(im), f"observation {i}") for i, im in enumerate(ep.observations))
        parts.append(f'<p>Observations in order:</p><div class="thumbs">{thumbs}</div>')
    parts.append("</div>")
    return "".join(parts)


def sample_html(sample_id: str, entries: list[tuple[str, dict[str, Any], Path]], workdir: Path,
                query: str, cache: Any, samples: dict[Path, dict[str, dict[str, Any]]]) -> str:
    """One sample, every method of the report side by side."""
    cols = []
    for label, row, bench in entries:
        try:
            cols.append(method_html(row, bench, workdir, label, cache, samples.setdefault(bench, _samples(bench))))
        except Exception as e:
            if writing(e, workdir):
                raise  # the report's own files cannot be written: the report fails, naming the file
            warnings.warn(f"episode {sample_id} of {label}: {e}", stacklevel=2)
            cols.append(f"<div class='method'><h4>{html.escape(label)}</h4><p>(could not be drawn: "
                        f"{html.escape(str(e))})</p></div>")
    return (f'<div class="ep"><h3>{html.escape(sample_id)}: {html.escape(query)}</h3>'
            f'<div class="side">{"".join(cols)}</div></div>')


def _samples(bench: Path) -> dict[str, dict[str, Any]]:
    return sample_records(bench)


def write_html(
    items: Sequence[RunSummary], runs: Sequence[RunData], out: Path, tables: Sequence[Table],
    *, plots: dict[str, Path] | None = None, episodes: int = 4, title: str = "ChangingGrounding report",
) -> Path:
    """Write ``out/index.html``; returns its path."""
    out.mkdir(parents=True, exist_ok=True)
    body = [f"<h1>{html.escape(title)}</h1>"]

    warning = mixed_benchmarks(runs)
    if warning:
        body.append(f"<p class='bad'><b>Warning:</b> {html.escape(warning)}</p>")
    prov = "".join(f"<li>{html.escape(line)}</li>" for line in report_provenance(runs, items))
    body.append(f"<h2>Provenance</h2><ul>{prov}</ul>")
    several = len({it.perception for it in items}) > 1
    body.append("<h2>Tables</h2>" + "".join(table_html(t, perception=several) for t in tables))
    if plots:
        body.append("<h2>Plots</h2>")
        for name, path in plots.items():
            if Path(path).is_file():
                body.append(f"<figure>{img_tag(Path(path).read_bytes(), name, 560)}<figcaption>{html.escape(name)}"
                            "</figcaption></figure>")
    body.append("<h2>Episodes: the same samples, every method side by side</h2>")
    body += _gallery(items, runs, out, episodes)
    page = (f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{CSS}</style></head><body>{''.join(body)}<script>{CHECK_JS}</script></body></html>")
    path = out / "index.html"
    atomic_write(path, page)
    return path


def _gallery(items: Sequence[RunSummary], runs: Sequence[RunData], out: Path, episodes: int) -> list[str]:
    """Samples picked from the first run (hits and misses in turn), shown for every method."""
    groups = [it for it in items if it.run is not None]
    if not groups or not runs:
        return ["<p>(no runs)</p>"]
    first = next((r for r in runs if r.path == groups[0].run), runs[0])
    picked = [r["sample_id"] for r in pick_episodes(RunData(first.path, first.config, groups[0].rows), episodes)]
    bench_of = {run.path: run.config.get("bench") for run in runs}
    cache, samples, parts = WorkerCache(), {}, []
    for sid in picked:
        entries, query = [], ""
        for it in groups:
            bench = bench_of.get(it.run)
            row = next((r for r in it.rows if r["sample_id"] == sid and r.get("status") == "ok"), None)
            if row is None or not bench:
                continue
            query = query or _queries(Path(bench)).get(sid, "")
            entries.append((it.label, row, Path(bench)))
        if entries:
            parts.append(sample_html(sid, entries, out, query, cache, samples))
    return parts or ["<p>(no finished episodes)</p>"]
