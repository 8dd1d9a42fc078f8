"""Oracle detector and segmenter: boxes and masks read from the instance layer (``require_truth``).

``OracleDetector.detect(frame, phrases)``: every instance visible in the frame
(at least 0.05% of the image) whose category, from the label map, equals a
phrase after normalisation gets a box = the bounding box of its mask (inclusive
pixel centres), score 0.9, label = the phrase. Noise (``NoiseModel``): a true
box is dropped with ``NoiseModel.error_probability(miss_rate, difficulty)``,
the difficulty being the instance's visible fraction, size in the frame,
brightness and edge contrast (the detector sees the frame itself, not a
stitched thumbnail); Poisson(``false_positive_rate``) false boxes
per phrase, each on another visible object (not wall/floor/ceiling), labelled
with the phrase (score 0.3-0.6); Gaussian ``box_jitter_px`` on every coordinate.

``OracleSegmenter.segment(frame, box, point)``: the instance the prompt points
at: the one under ``point`` when its mask's bounding box fits the box at least
half as well (2D IoU) as the best-fitting instance's, else the best-fitting
instance (``instance_in_box``). Its mask, restricted to the box plus a 3 px margin, is
eroded by ``mask_erode_px`` and dilated by a seeded 0..2x ``mask_bleed_px`` (into
whatever lies around it: a real segmenter's bleed into background).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from cgb.frame import Frame
from cgb.perception.detections import Detections2D, box_iou_2d
from cgb.perception.oracle.evidence import Seen, frame_evidence
from cgb.perception.oracle.noise import (
    Difficulty,
    LazyRng,
    NoiseModel,
    frame_key,
    question_rng,
    resolve_noise,
)
from cgb.perception.query import normalize_category
from cgb.truth import require_truth

TRUE_SCORE = 0.9
"""Confidence of a true detection."""
MASK_MARGIN_PX = 3
"""Masks may extend this many pixels beyond the prompt box."""
_STRUCTURE = frozenset({"wall", "floor", "ceiling"})


def _window(box: np.ndarray, shape: tuple[int, int], margin: int) -> tuple[int, int, int, int]:
    h, w = shape
    b = np.asarray(box, np.float64).reshape(4)
    if not np.all(np.isfinite(b)):
        raise ValueError(f"oracle segmenter: box {b.tolist()} is not finite")
    x0 = int(np.clip(np.floor(min(b[0], b[2])) - margin, 0, w - 1))
    y0 = int(np.clip(np.floor(min(b[1], b[3])) - margin, 0, h - 1))
    x1 = int(np.clip(np.ceil(max(b[0], b[2])) + margin, 0, w - 1))
    y1 = int(np.clip(np.ceil(max(b[1], b[3])) + margin, 0, h - 1))
    return x0, y0, x1, y1


def seen_difficulty(seen: Seen, scale: float = 1.0, **more: object) -> Difficulty:
    """The difficulty of recognising ``seen`` in an image shown at ``scale``."""
    return Difficulty(
        visible_fraction=seen.visible_fraction, size_px=seen.size_px(scale),
        brightness=seen.brightness, contrast=seen.contrast, **more,  # type: ignore[arg-type]
    )


def instance_in_box(truth: np.ndarray, box: np.ndarray, point: np.ndarray | None = None) -> int:
    """objectId a box (and optional (u, v) point) prompts for; 0 when the box holds no instance.

    Among the instances with pixels in the box, the best fit is the one whose
    whole mask has the bounding box of highest IoU with ``box`` (ties: more
    pixels inside the box). The whole mask matters: the shelf behind a box on
    it fills the box too, but its own bounding box is much larger.
    """
    x0, y0, x1, y1 = _window(box, truth.shape, 0)
    region = truth[y0 : y1 + 1, x0 : x1 + 1]
    inside = np.bincount(region.ravel())
    ids = [int(i) for i in np.nonzero(inside)[0] if i != 0]
    if not ids:
        return 0
    slices = ndimage.find_objects(truth, max_label=max(ids))
    bbs = np.array(
        [[su.start, sv.start, su.stop - 1, sv.stop - 1] for sv, su in (slices[i - 1] for i in ids)],
        np.float64,
    )
    iou = box_iou_2d(bbs, np.asarray(box, np.float64).reshape(1, 4))[:, 0]
    fits = {i: float(v) for i, v in zip(ids, iou, strict=True)}
    best = max(ids, key=lambda k: (fits[k], inside[k], -k))
    if point is not None:
        u, v = (int(round(float(c))) for c in np.asarray(point).reshape(2))
        if 0 <= v < truth.shape[0] and 0 <= u < truth.shape[1]:
            at = int(truth[v, u])
            if at in fits and fits[at] >= 0.5 * fits[best]:
                return at
    return best


class OracleDetector:
    """Open-vocabulary detection from the frame's instance image and the label map."""

    def __init__(
        self, labels: dict[str, dict[int, str]], *, noise: str | NoiseModel = "none", seed: int = 0
    ) -> None:
        self.labels = labels
        self.noise = resolve_noise(noise)
        self.seed = int(seed)
        self.name = f"oracle/{self.noise.name}"

    def detect(self, frame: Frame, phrases: list[str]) -> Detections2D:
        """Boxes of visible instances whose category matches a phrase (labels = the phrase)."""
        ev = frame_evidence(frame)
        if frame.scan_id not in self.labels:
            raise ValueError(
                f"OracleDetector: no labels for scan {frame.scan_id!r} (frame {frame.frame_id})"
            )
        scan_labels = self.labels[frame.scan_id]
        rng = LazyRng(lambda: question_rng(self.seed, "detect", frame_key(frame), list(phrases)))
        nz = self.noise
        h, w = frame.shape
        boxes: list[list[float]] = []
        scores: list[float] = []
        labels: list[str] = []
        seen: set[str] = set()
        ids = sorted(i for i in ev.seen if i in scan_labels and ev.detectable(i))
        for phrase in phrases:
            norm = normalize_category(phrase)
            if not norm or norm in seen:
                continue
            seen.add(norm)
            matching = [i for i in ids if normalize_category(scan_labels[i]) == norm]
            for i in matching:
                p_miss = nz.error_probability(nz.miss_rate, seen_difficulty(ev.seen[i]))
                if p_miss and rng.random() < p_miss:
                    continue
                boxes.append(list(map(float, ev.seen[i].bbox)))
                scores.append(TRUE_SCORE)
                labels.append(phrase)
            # A confusion is another object, not the room's structure (its boxes span the view).
            others = [
                i for i in ids if i not in matching and scan_labels[i].lower() not in _STRUCTURE
            ]
            n_false = (
                int(rng.poisson(nz.false_positive_rate)) if nz.false_positive_rate and others else 0
            )
            for _ in range(n_false):
                i = others[int(rng.integers(len(others)))]
                boxes.append(list(map(float, ev.seen[i].bbox)))
                scores.append(float(rng.uniform(0.3, 0.6)))
                labels.append(phrase)
        xyxy = np.array(boxes, np.float32).reshape(-1, 4)
        if nz.box_jitter_px and len(xyxy):
            xyxy = xyxy + rng.normal(0, nz.pixels(nz.box_jitter_px, w), xyxy.shape).astype(
                np.float32
            )
            xyxy[:, [0, 2]] = np.clip(np.sort(xyxy[:, [0, 2]], axis=1), 0, w - 1)
            xyxy[:, [1, 3]] = np.clip(np.sort(xyxy[:, [1, 3]], axis=1), 0, h - 1)
        return Detections2D(xyxy, np.array(scores, np.float32), labels)


class OracleSegmenter:
    """Promptable segmentation from the frame's instance image."""

    def __init__(self, *, noise: str | NoiseModel = "none", seed: int = 0) -> None:
        self.noise = resolve_noise(noise)
        self.seed = int(seed)
        self.name = f"oracle/{self.noise.name}"

    def segment(self, frame: Frame, box: np.ndarray, point: np.ndarray | None = None) -> np.ndarray:
        """(H, W) bool mask of the instance the box (and point) prompt for; all False if none."""
        truth = require_truth(frame)
        h, w = truth.shape
        mask = np.zeros((h, w), bool)
        obj = instance_in_box(truth, box, point)
        if obj == 0:
            return mask
        x0, y0, x1, y1 = _window(box, (h, w), MASK_MARGIN_PX)
        local = truth[y0 : y1 + 1, x0 : x1 + 1] == obj
        nz = self.noise
        erode = int(round(nz.pixels(nz.mask_erode_px, w)))
        bleed = 0
        if nz.mask_bleed_px > 0:  # the amount varies per prompt: 0 .. 2x the preset
            rng = question_rng(
                self.seed, "segment", frame_key(frame), np.round(np.asarray(box, float), 1), point
            )
            bleed = int(round(rng.uniform(0, 2 * nz.pixels(nz.mask_bleed_px, w))))
        if erode > 0:
            local = ndimage.binary_erosion(local, iterations=erode)
        if bleed > 0:
            local = ndimage.binary_dilation(local, iterations=bleed)
        mask[y0 : y1 + 1, x0 : x1 + 1] = local
        return mask
