"""Benchmark metrics from result rows: accuracy at IoU thresholds and exploration cost.

A row is a mapping with (at least) ``iou`` (float or None), ``status``
(``ok`` | ``failed``), ``unique`` (bool/int), ``relation``, ``target_status``,
``anchor_status`` and the cost columns ``actions``, ``trans_s``, ``rot_s``
(seconds) — what ``cgb.run.store.ResultStore`` holds. A failed sample or a
missing prediction counts IoU 0. Failed samples still count their cost: the
robot moved before the failure. A hit is IoU >= threshold (as ScanRefer,
ReferIt3D and VLM-Grounder score).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

from cgb.benchmark.record import COARSE_TYPE, RELATIONS
from cgb.run.rows import anchor_group, row_iou

THRESHOLDS = (0.25, 0.5)
PAPER_COST_UNIT_S = 1000.0
"""The paper's Table 1 gives C_trans/C_rot/C_m as totals over samples in units of 1,000 s."""


@dataclass
class Accuracy:
    """Hits at IoU 0.25 and 0.5 over ``n`` samples."""

    n: int = 0
    hits25: int = 0
    hits50: int = 0

    @property
    def acc25(self) -> float:
        """Acc@0.25 as a fraction (0 when empty)."""
        return self.hits25 / self.n if self.n else 0.0

    @property
    def acc50(self) -> float:
        """Acc@0.5 as a fraction (0 when empty)."""
        return self.hits50 / self.n if self.n else 0.0

    def add(self, iou: float) -> None:
        self.n += 1
        self.hits25 += iou >= THRESHOLDS[0]
        self.hits50 += iou >= THRESHOLDS[1]

    def to_dict(self) -> dict[str, float]:
        return {"n": self.n, "acc25": self.acc25, "acc50": self.acc50}


@dataclass
class CostStats:
    """Exploration cost over ``n`` samples: sums in seconds; means and the paper's unit derived."""

    n: int = 0
    actions: float = 0.0
    trans_s: float = 0.0
    rot_s: float = 0.0

    def add(self, row: Mapping[str, Any]) -> None:
        self.n += 1
        self.actions += float(row.get("actions") or 0)
        self.trans_s += float(row.get("trans_s") or 0.0)
        self.rot_s += float(row.get("rot_s") or 0.0)

    @property
    def total_s(self) -> float:
        return self.trans_s + self.rot_s

    def mean(self, name: str) -> float:
        """Per-sample mean of ``actions``, ``trans_s``, ``rot_s`` or ``total_s``."""
        return getattr(self, name) / self.n if self.n else 0.0

    def paper(self, name: str) -> float:
        """Total over samples in the paper's unit (1,000 s) for ``trans_s``, ``rot_s``, ``total_s``."""
        return getattr(self, name) / PAPER_COST_UNIT_S

    def to_dict(self) -> dict[str, float]:
        out: dict[str, float] = {"n": self.n, "mean_actions": self.mean("actions")}
        for k in ("trans_s", "rot_s", "total_s"):
            out[f"mean_{k}"] = self.mean(k)
            out[f"total_{k[:-2]}_ks"] = self.paper(k)
        return out


@dataclass
class Summary:
    """All metrics of one (method, perception, config) group of rows."""

    n: int = 0
    failed: int = 0
    """Rows with status ``failed`` (counted as IoU 0)."""
    missing: int = 0
    """Expected samples without any row (counted as IoU 0, no cost)."""
    no_prediction: int = 0
    """Successful rows whose method gave no box."""
    overall: Accuracy = field(default_factory=Accuracy)
    unique: Accuracy = field(default_factory=Accuracy)
    multiple: Accuracy = field(default_factory=Accuracy)
    by_relation: dict[str, Accuracy] = field(default_factory=dict)
    by_coarse: dict[str, Accuracy] = field(default_factory=dict)
    by_target_status: dict[str, Accuracy] = field(default_factory=dict)
    by_anchor_status: dict[str, Accuracy] = field(default_factory=dict)
    cost: CostStats = field(default_factory=CostStats)
    vlm_calls: int = 0
    cost_usd: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        d = {k: v for k, v in asdict(self).items() if not isinstance(v, dict)}
        for name in ("overall", "unique", "multiple"):
            d[name] = getattr(self, name).to_dict()
        for name in ("by_relation", "by_coarse", "by_target_status", "by_anchor_status"):
            d[name] = {k: a.to_dict() for k, a in getattr(self, name).items()}
        d["cost"] = self.cost.to_dict()
        return d


def _ordered(groups: dict[str, Accuracy], order: Iterable[str]) -> dict[str, Accuracy]:
    order = list(order)
    keys = sorted(groups, key=lambda k: (order.index(k) if k in order else len(order), k))
    return {k: groups[k] for k in keys}


def summarize(rows: Iterable[Mapping[str, Any]], expected_ids: Iterable[str] | None = None) -> Summary:
    """Metrics over rows (one per sample). With ``expected_ids``, absent samples count IoU 0."""
    s = Summary()
    seen: set[str] = set()
    for row in rows:
        seen.add(str(row.get("sample_id", "")))
        iou = row_iou(row)
        s.n += 1
        if row.get("status", "ok") != "ok":
            s.failed += 1
        elif row.get("iou") is None or row.get("pred_box") in (None, "null"):
            s.no_prediction += 1
        s.overall.add(iou)
        (s.unique if bool(row.get("unique")) else s.multiple).add(iou)
        rel = str(row.get("relation", ""))
        s.by_relation.setdefault(rel, Accuracy()).add(iou)
        s.by_coarse.setdefault(COARSE_TYPE.get(rel, rel), Accuracy()).add(iou)
        s.by_target_status.setdefault(str(row.get("target_status") or "static"), Accuracy()).add(iou)
        s.by_anchor_status.setdefault(anchor_group(row.get("anchor_status")), Accuracy()).add(iou)
        s.cost.add(row)
        s.vlm_calls += int(row.get("vlm_calls") or 0)
        s.cost_usd += float(row.get("cost_usd") or 0.0)
    if expected_ids is not None:
        for sid in expected_ids:
            if sid not in seen:
                s.missing += 1
                s.n += 1
                s.overall.add(0.0)
    s.by_relation = _ordered(s.by_relation, RELATIONS)
    s.by_coarse = _ordered(s.by_coarse, ("horizontal", "vertical", "support", "between"))
    s.by_target_status = _ordered(s.by_target_status, ("static", "moved", "added"))
    s.by_anchor_status = _ordered(s.by_anchor_status, ("static", "moved", "added"))
    return s
