"""Module diagnostics: the evaluator scores a method's trace against ground truth.

The method never sees ground truth; its trace names the frames it chose
(``"<scan>/<frame>"`` keys, see ``cgb.methods.base.frame_key``). The evaluator
looks those frames up again (memory frames from the store, observations from
the episode) and checks, with the frames' instance images, whether each module
did its job - the paper's module success table:

* ``query_analysis``: target class and anchor classes equal the sample's;
* ``classification``: verifiable flag equals the relation's;
* ``preselection``: the frames kept by view pre-selection include one showing
  the target (VLM-Grounder's pre-selection; MCG's memory pre-selection is
  scored on the anchor, which is what it looks for);
* ``image_choice``: the chosen target image shows the target;
* ``detection``: a detection box in the target image lies on the target;
* ``box_choice``: the chosen box lies on the target;
* ``projection``: the final box has IoU >= 0.25.

A module that did not run in an episode is ``None`` (not counted).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from cgb.benchmark.record import Sample
from cgb.frame import Frame

MODULES = (
    "query_analysis", "classification", "preselection", "image_choice", "detection", "box_choice", "projection",
)

#: A frame "shows" an object when at least this share of its pixels are the object.
MIN_VISIBLE = 0.001


def _norm(s: str) -> str:
    return " ".join(str(s).lower().replace("_", " ").split())


def shows(frame: Frame | None, object_id: int) -> bool | None:
    if frame is None or frame.truth is None:
        return None
    return bool((frame.truth == object_id).mean() >= MIN_VISIBLE)


def box_object(frame: Frame, box: list[float]) -> int:
    """The most frequent non-zero instance id inside an xyxy box (0 if none)."""
    h, w = frame.shape
    x0, y0 = max(0, int(np.floor(box[0]))), max(0, int(np.floor(box[1])))
    x1, y1 = min(w, int(np.ceil(box[2])) + 1), min(h, int(np.ceil(box[3])) + 1)
    ids = frame.truth[y0:y1, x0:x1].ravel() if frame.truth is not None else np.zeros(0, int)
    ids = ids[ids > 0]
    if len(ids) == 0:
        return 0
    vals, counts = np.unique(ids, return_counts=True)
    return int(vals[np.argmax(counts)])


def _first(events: list[dict[str, Any]], module: str) -> dict[str, Any] | None:
    return next((e for e in events if e.get("module") == module), None)


def _last(events: list[dict[str, Any]], module: str) -> dict[str, Any] | None:
    return next((e for e in reversed(events) if e.get("module") == module), None)


def diagnose(
    sample: Sample, trace: dict[str, Any], lookup: Callable[[str], Frame | None], iou: float
) -> dict[str, bool | None]:
    """Success (True/False) or not-run (None) of each module for one episode."""
    ev = trace.get("events", [])
    out: dict[str, bool | None] = dict.fromkeys(MODULES)
    qa = _first(ev, "query_analysis")
    if qa is not None:
        out["query_analysis"] = _norm(qa.get("target_class", "")) == _norm(sample.target_label) and sorted(
            map(_norm, qa.get("anchor_classes", []))
        ) == sorted(map(_norm, sample.anchor_labels))
    cl = _first(ev, "classification")
    if cl is not None:
        out["classification"] = bool(cl.get("verifiable")) == sample.verifiable
    pre = _first(ev, "preselection")
    mem_pre = _first(ev, "memory_preselection")
    if pre is not None:
        out["preselection"] = any(shows(lookup(k), sample.target_id) for k in pre.get("kept", []))
    elif mem_pre is not None and sample.anchor_ids:
        out["preselection"] = any(shows(lookup(k), sample.anchor_ids[0]) for k in mem_pre.get("kept", []))
    chosen = _last(ev, "target_image") or _last(ev, "image_selection")
    if chosen is not None:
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


def module_table(rows: list[dict[str, bool | None]]) -> dict[str, dict[str, float | int]]:
    """Per module: runs (episodes where it ran), successes and success rate in percent."""
    table = {}
    for m in MODULES:
        vals = [r.get(m) for r in rows if r.get(m) is not None]
        n = len(vals)
        k = sum(bool(v) for v in vals)
        table[m] = {"runs": n, "successes": k, "rate": 100.0 * k / n if n else float("nan")}
    return table


def module_success_table(items: Any) -> Any:
    """The paper's module success table: per method, success rate (%) of each module (runs in brackets)."""
    from cgb.eval.types import Table

    cols = ["method", "perception", *MODULES]
    rows = []
    for it in items:
        diag = [r.get("modules") for r in it.rows if isinstance(r.get("modules"), dict)]
        t = module_table(diag)
        rows.append([it.label, it.perception, *(
            None if t[m]["runs"] == 0 else f"{t[m]['rate']:.0f} ({t[m]['runs']})" for m in MODULES
        )])
    return Table("modules", "Module success rate, % (episodes where the module ran)", cols, rows)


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
    return Table("module_times", "Mean seconds per sample in each module", cols, rows,
                 formats=dict.fromkeys(keep, ".3f"))
