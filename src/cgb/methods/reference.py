"""Simple honest reference methods that exercise the environment end to end.

``LookAroundLargest`` (``lookaround``): ask the VLM for the target class, turn
on the spot at the start pose (18 views, 20 degree steps, pitched 20 degrees down), detect the target
class in every view, keep the largest detection, segment it and back-project
its masked depth to a box. ``NoOp`` (``noop``): looks at nothing and answers
nothing (zero cost; measures the runner's own overhead).

Both use only the environment and the perception bundle; neither reads the
frames' instance-id layer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any

import numpy as np

from cgb.geometry import Box3D, statistical_outlier_removal
from cgb.methods.base import Prediction, Trace
from cgb.perception.base import Perception
from cgb.perception.questions import QueryAnalysis, ask_with_feedback

if TYPE_CHECKING:
    from cgb.env.environment import GroundingEnv
    from cgb.frame import Frame


@dataclass
class LookAroundConfig:
    """Options of ``LookAroundLargest`` (``--method-option key=value``)."""

    views: int = 18
    """Number of views of the turn on the spot."""
    step_deg: float = 20.0
    """Yaw step between views, degrees (counter-clockwise)."""
    pitch_deg: float = -20.0
    """Camera pitch of every view, degrees (positive looks up); slightly down, as MCG's
    omnidirectional scan, so that furniture below the 1.4 m camera height is in view."""
    min_points: int = 10
    """Fewest back-projected points that make a box."""


def _typed_config(cls: type, options: dict) -> Any:
    """``cls(**options)`` with each value converted to its field's type (a clear error if it can't be)."""
    known = {f.name: f for f in fields(cls)}
    out = {}
    for k, v in options.items():
        if k not in known:
            raise TypeError(f"unknown option {k!r}; options: {', '.join(known)}")
        kind = type(known[k].default)
        try:
            out[k] = kind(v)
        except (TypeError, ValueError):
            raise TypeError(f"option {k!r}: expected {kind.__name__}, got {v!r}") from None
    return cls(**out)


def mask_points(frame: Frame, mask: np.ndarray, *, min_depth: float = 0.25) -> np.ndarray:
    """(N, 3) float32 world points of ``mask`` pixels with depth beyond ``min_depth`` metres."""
    depth = np.where(frame.depth > min_depth, frame.depth, 0).astype(np.float32)
    return frame.intrinsics.backproject(depth, frame.pose, np.asarray(mask, bool))


def points_to_box(points: np.ndarray, min_points: int) -> Box3D | None:
    """Axis-aligned box of ``points`` after statistical outlier removal (None if too few)."""
    if len(points) < min_points:
        return None
    kept = statistical_outlier_removal(points, k=5, std_ratio=1.0) if len(points) > 10 else points
    return Box3D.from_points(kept if len(kept) >= min_points else points)


class LookAroundLargest:
    """Turn at the start pose, box the largest detection of the target class."""

    name = "lookaround"

    def __init__(self, perception: Perception, **options: Any) -> None:
        self.perception = perception
        self.config = _typed_config(LookAroundConfig, options)

    def run(self, env: GroundingEnv) -> Prediction:
        cfg, p, trace = self.config, self.perception, Trace()
        with trace.timed("query_analysis"):
            qa = ask_with_feedback(p.vlm, QueryAnalysis(query=env.query))
        trace.add_usage(qa)
        target = getattr(qa, "target_class", "") if qa.valid else ""
        trace.log("query_analysis", valid=qa.valid, target_class=target)
        if not target:
            return Prediction(None, trace)
        best: tuple[float, Frame, np.ndarray] | None = None
        for i in range(cfg.views):
            pose = env.start_pose.yawed(math.radians(cfg.step_deg) * i)
            if cfg.pitch_deg:
                pose = pose.pitched(math.radians(cfg.pitch_deg))
            with trace.timed("observe"):
                frame = env.observe(pose)
            with trace.timed("detection"):
                dets = p.detector.detect(frame, [target])
            if len(dets) == 0:
                continue
            j = int(np.argmax(dets.area))
            if best is None or float(dets.area[j]) > best[0]:
                best = (float(dets.area[j]), frame, dets.xyxy[j].copy())
        if best is None:
            trace.log("detection", found=False)
            return Prediction(None, trace)
        area, frame, xyxy = best
        trace.log("detection", found=True, view=frame.frame_id, box=[float(v) for v in xyxy], area=area)
        with trace.timed("segmentation"):
            centre = np.array([(xyxy[0] + xyxy[2]) / 2, (xyxy[1] + xyxy[3]) / 2], np.float32)
            mask = p.segmenter.segment(frame, xyxy, centre)
        with trace.timed("projection"):
            box = points_to_box(mask_points(frame, mask), cfg.min_points)
        trace.log("projection", pixels=int(np.count_nonzero(mask)), box=None if box is None else box.to_list())
        env.submit(box)
        return Prediction(box, trace)


class NoOp:
    """Looks at nothing, answers nothing."""

    name = "noop"

    def __init__(self, perception: Perception, **options: object) -> None:
        if options:
            raise TypeError(f"noop takes no options, got {sorted(options)}")
        self.perception = perception

    def run(self, env: GroundingEnv) -> Prediction:
        return Prediction(None, Trace())
