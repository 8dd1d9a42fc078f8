"""Module diagnostics: the paper's module success table, scored against ground truth from a trace.

The method never sees ground truth; its trace names the frames it chose
(``"<scan>/<frame>"`` keys, see ``cgb.methods.base.frame_key``). The evaluator
looks those frames up again (memory frames from the store, observations from
the episode) and checks with their instance images whether each module did
its job. One episode's outcomes (``diagnose``), with the paper's definitions
(appendix, "Success rate"):

* ``query_analysis`` (QAS): target class and anchor classes equal the
  sample's (after the benchmark's category merge);
* ``classification`` (QCS): the verifiable flag equals the relation's;
* ``view_preselection`` (VP): the views the final target-image choice was
  made among include one showing the target. For MCG these are the views of
  the scan (SRAS, OSS, fallback) the chosen image belongs to, or, when the
  target image is a revisit of a remembered view, the memory frames the
  retrieval chose from; for VLM-Grounder-style methods, the frames kept by
  view pre-selection; an explicit ``candidates`` list in the choosing event
  overrides both;
* ``image_choice`` (VCI): the chosen target image shows the target;
* ``detection`` (OD): a detection box in the target image lies on the target
  (``box_object``: of the objects in the box, the one whose mask box it
  overlaps best, at 2D IoU >= 0.3);
* ``box_choice`` (SRI): the chosen box lies on the target;
* ``projection`` (MP): the final box has 3D IoU >= 0.25.

A module that did not run is ``None``. Rates (``module_table``) follow the
paper's chain, in which each stage is counted on the episodes that reached it
with every earlier stage right: MRGS = VP then VCI, MS = OD then SRI then MP
(so MRGS = VP x VCI and MS = OD x SRI x MP, and Total = MRGS x MS); QAS and
QCS count every episode where they ran. ``benchmarks/oracle_rates.py`` and
``cgb report --modules`` both use ``module_table``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from cgb.benchmark.record import Sample
from cgb.frame import Frame
from cgb.scenes import categories

#: Per-episode module outcomes, in pipeline order.
MODULES = (
    "query_analysis", "classification", "view_preselection", "image_choice", "detection", "box_choice",
    "projection",
)
#: The paper's abbreviations.
ABBREVIATIONS = {
    "query_analysis": "QAS", "classification": "QCS", "view_preselection": "VP", "image_choice": "VCI",
    "detection": "OD", "box_choice": "SRI", "projection": "MP", "mrgs": "MRGS", "ms": "MS", "total": "Total",
}
#: The chain: each module counted on the episodes where every earlier one succeeded.
CHAIN = ("view_preselection", "image_choice", "detection", "box_choice", "projection")
#: The paper's module table (MCG, GPT-4.1, 50 samples), percent.
PAPER_RATES = {
    "total": 36, "query_analysis": 100, "classification": 100, "mrgs": 56, "ms": 64,
    "view_preselection": 70, "image_choice": 80, "detection": 89, "box_choice": 96, "projection": 75,
}
#: Column order of the module table (the paper's).
TABLE_ORDER = ("total", "query_analysis", "classification", "mrgs", "ms", "view_preselection", "image_choice",
               "detection", "box_choice", "projection")

#: A frame "shows" an object when at least this share of its pixels are the object.
MIN_VISIBLE = 0.001
#: A box lies on the object whose mask box it overlaps best, with at least this 2D IoU.
MIN_BOX_IOU = 0.3
#: Observation batches that are a choice's candidate views (MCG's scans).
_SCANS = ("sras", "oss_target", "oss_anchor", "fallback", "no_memory")


def _category(name: str) -> str:
    label = " ".join(str(name).lower().replace("_", " ").split())
    return categories.lookup(label) or label


def same_class(a: str, b: str) -> bool:
    """Two class names denote one category of the benchmark's merge (or are the same words)."""
    return bool(str(a).strip()) and _category(a) == _category(b)


def shows(frame: Frame | None, object_id: int) -> bool | None:
    if frame is None or frame.truth is None:
        return None
    return bool((frame.truth == object_id).mean() >= MIN_VISIBLE)


def box_object(frame: Frame, box: list[float], min_iou: float = MIN_BOX_IOU) -> int:
    """The object an xyxy box lies on: among the instances with pixels inside it, the one whose
    mask box overlaps it best (2D IoU, at least ``min_iou``); 0 if none.

    A box's most frequent id is not enough: a chair's box holds more of the wall behind it
    than of the chair.
    """
    truth = frame.truth
    if truth is None:
        return 0
    h, w = frame.shape
    x0, y0 = max(0, int(np.floor(box[0]))), max(0, int(np.floor(box[1])))
    x1, y1 = min(w, int(np.ceil(box[2])) + 1), min(h, int(np.ceil(box[3])) + 1)
    inside = np.unique(truth[y0:y1, x0:x1])
    best, best_iou = 0, min_iou
    for oid in (int(i) for i in inside if i > 0):
        vs, us = np.nonzero(truth == oid)
        mb = (us.min(), vs.min(), us.max(), vs.max())
        iw = min(mb[2], box[2]) - max(mb[0], box[0])
        ih = min(mb[3], box[3]) - max(mb[1], box[1])
        inter = max(0.0, iw) * max(0.0, ih)
        union = (mb[2] - mb[0]) * (mb[3] - mb[1]) + (box[2] - box[0]) * (box[3] - box[1]) - inter
        iou = inter / union if union > 0 else 0.0
        if iou >= best_iou:
            best, best_iou = oid, iou
    return best


def _first(events: list[dict[str, Any]], module: str) -> dict[str, Any] | None:
    return next((e for e in events if e.get("module") == module), None)


def _last(events: list[dict[str, Any]], module: str) -> dict[str, Any] | None:
    return next((e for e in reversed(events) if e.get("module") == module), None)


def _batches(events: list[dict[str, Any]], scan: str) -> list[tuple[str, list[str]]]:
    """Observation batches of an episode in order: (purpose, frame keys of S_c observations)."""
    out, n = [], 0
    for e in events:
        if e.get("module") == "observe":
            count = int(e.get("count", 0))
            out.append((str(e.get("purpose", "")), [f"{scan}/{i}" for i in range(n, n + count)]))
            n += count
    return out


def candidate_views(sample: Sample, events: list[dict[str, Any]], chosen: dict[str, Any]) -> list[str] | None:
    """Frame keys the final target-image choice was made among (see the module docstring)."""
    if chosen.get("candidates"):
        return [str(k) for k in chosen["candidates"]]
    if chosen.get("module") == "image_selection":
        pre = _last(events, "preselection")
        return None if pre is None else list(pre.get("kept", []))
    batches = _batches(events, sample.current_scan)
    key = chosen.get("frame")
    batch = next((b for b in batches if key in b[1]), None) if key else None
    if batch is None:  # nothing chosen: the last scan the VLM chose from
        batch = next((b for b in reversed(batches) if b[0] in _SCANS), None)
    if batch is None:
        return None
    if batch[0].startswith("revisit"):  # the target image is a remembered view, revisited
        mem = _last(events, "memory_preselection")
        return None if mem is None else list(mem.get("kept", []))
    return batch[1]


def diagnose(
    sample: Sample, trace: dict[str, Any], lookup: Callable[[str], Frame | None], iou: float
) -> dict[str, bool | None]:
    """Success (True/False) or not-run (None) of each module for one episode."""
    ev = trace.get("events", [])
    out: dict[str, bool | None] = dict.fromkeys(MODULES)
    qa = _first(ev, "query_analysis")
    if qa is not None:
        anchors = [str(a) for a in qa.get("anchor_classes", [])]
        out["query_analysis"] = same_class(qa.get("target_class", ""), sample.target_label) and sorted(
            map(_category, anchors)) == sorted(map(_category, sample.anchor_labels))
    cl = _first(ev, "classification")
    if cl is not None:
        out["classification"] = bool(cl.get("verifiable")) == sample.verifiable
    chosen = _last(ev, "target_image") or _last(ev, "image_selection")
    if chosen is not None:
        views = candidate_views(sample, ev, chosen)
        if views is not None:
            out["view_preselection"] = any(shows(lookup(k), sample.target_id) for k in views)
        key = chosen.get("frame")
        out["image_choice"] = bool(key) and bool(shows(lookup(key), sample.target_id))
    bc = _last(ev, "box_choice")
    if bc is not None and bc.get("frame"):
        frame = lookup(bc["frame"])
        if frame is not None and frame.truth is not None:
            boxes = bc.get("boxes", [])
            out["detection"] = any(box_object(frame, b) == sample.target_id for b in boxes)
            out["box_choice"] = bc.get("box") is not None and box_object(frame, bc["box"]) == sample.target_id
    if out["image_choice"] is not None or bc is not None or _last(ev, "projection") is not None:
        out["projection"] = iou >= 0.25
    return out


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95% Wilson score interval of a rate k/n, in percent ((nan, nan) for n = 0)."""
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (100 * max(0.0, mid - half), 100 * min(1.0, mid + half))


def _rate(k: int, n: int) -> dict[str, Any]:
    lo, hi = wilson(k, n)
    return {"runs": n, "successes": k, "rate": 100.0 * k / n if n else math.nan, "low": lo, "high": hi}


def module_table(rows: list[dict[str, bool | None]]) -> dict[str, dict[str, Any]]:
    """Per module: runs, successes, rate and 95% interval (percent), the paper's way.

    QAS and QCS count every episode where they ran. The chain VP -> VCI -> OD
    -> SRI -> MP counts each module on the episodes where it ran and every
    earlier chain module succeeded. MRGS = VP and VCI right (over episodes
    with VP scored); MS = OD, SRI and MP right (over episodes with MRGS
    right); Total = both.
    """
    rows = [r for r in rows if isinstance(r, dict)]
    table: dict[str, dict[str, Any]] = {}
    for m in ("query_analysis", "classification"):
        vals = [bool(r[m]) for r in rows if r.get(m) is not None]
        table[m] = _rate(sum(vals), len(vals))
    reached = [r for r in rows if r.get(CHAIN[0]) is not None]
    for m in CHAIN:
        ran = [r for r in reached if r.get(m) is not None]
        table[m] = _rate(sum(bool(r[m]) for r in ran), len(ran))
        reached = [r for r in ran if r[m]]
    scored = [r for r in rows if r.get(CHAIN[0]) is not None]
    mrgs = [bool(r.get("view_preselection")) and bool(r.get("image_choice")) for r in scored]
    table["mrgs"] = _rate(sum(mrgs), len(mrgs))
    after = [r for r, ok in zip(scored, mrgs, strict=True) if ok]
    ms = [all(bool(r.get(m)) for m in CHAIN[2:]) for r in after]
    table["ms"] = _rate(sum(ms), len(ms))
    table["total"] = _rate(sum(ms), len(scored))
    return table


def format_rate(cell: dict[str, Any], intervals: bool = False) -> str | None:
    """``"80 (41)"`` or, with ``intervals``, ``"80 [66-89] (41)"``; None when the module never ran."""
    if not cell["runs"]:
        return None
    text = f"{cell['rate']:.0f}"
    if intervals:
        text += f" [{cell['low']:.0f}-{cell['high']:.0f}]"
    return f"{text} ({cell['runs']})"


def module_success_table(items: Any, intervals: bool = True) -> Any:
    """The paper's module success table: per method, each module's rate (%), 95% interval and runs."""
    from cgb.eval.types import Table

    cols = ["method", "perception", *(ABBREVIATIONS[m] for m in TABLE_ORDER)]
    rows = []
    for it in items:
        diag = [r.get("modules") for r in it.rows if isinstance(r.get("modules"), dict)]
        t = module_table(diag)
        rows.append([it.label, it.perception, *(format_rate(t[m], intervals) for m in TABLE_ORDER)])
    rows.append(["paper (MCG, GPT-4.1)", "", *(str(PAPER_RATES[m]) for m in TABLE_ORDER)])
    title = ("Module success rate, % [95% interval] (episodes counted): QAS, QCS over all episodes; "
             "VP, VCI, OD, SRI, MP each over the episodes where every earlier stage was right")
    return Table("modules", title, cols, rows)


def module_time_table(items: Any, top: int = 12) -> Any:
    """Mean wall seconds per sample spent in each traced module (the most expensive ``top``)."""
    from cgb.eval.types import Table

    per_method = []
    names: dict[str, float] = {}
    for it in items:
        sums: dict[str, float] = {}
        n = 0
        for r in it.rows:
            tr = r.get("trace")
            if not isinstance(tr, dict):
                continue
            n += 1
            for k, v in (tr.get("timings") or {}).items():
                sums[k] = sums.get(k, 0.0) + float(v)
        means = {k: v / n for k, v in sums.items()} if n else {}
        for k, v in means.items():
            names[k] = max(names.get(k, 0.0), v)
        per_method.append((it, means, n))
    keep = sorted(names, key=lambda k: -names[k])[:top]
    cols = ["method", "samples", *keep]
    rows = [[it.label, n, *(means.get(k) for k in keep)] for it, means, n in per_method]
    return Table("module_times", "Mean seconds per sample in each traced module", cols, rows,
                 formats=dict.fromkeys(keep, ".3f"))
