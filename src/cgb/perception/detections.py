"""``Detections2D``: the one small typed core type every detector returns and
every pipeline step takes (supervision's ``Detections`` idea)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(eq=False)
class Detections2D:
    """2D detections in one image, in pixels (pixel-centre convention)."""

    xyxy: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), np.float32))
    """(N, 4) float32 boxes [x0, y0, x1, y1] in pixels."""
    scores: np.ndarray = field(default_factory=lambda: np.zeros((0,), np.float32))
    """(N,) float32 confidences in [0, 1]."""
    labels: list[str] = field(default_factory=list)
    """(N,) phrase each box was detected for."""
    masks: np.ndarray | None = None
    """(N, H, W) bool instance masks, when a segmenter filled them."""

    def __post_init__(self) -> None:
        self.xyxy = np.asarray(self.xyxy, dtype=np.float32).reshape(-1, 4)
        self.scores = np.asarray(self.scores, dtype=np.float32).reshape(-1)
        self.labels = list(self.labels)
        n = len(self.xyxy)
        if len(self.scores) != n or len(self.labels) != n:
            raise ValueError(
                f"Detections2D: {n} boxes, {len(self.scores)} scores, {len(self.labels)} labels"
            )
        if self.masks is not None:
            self.masks = np.asarray(self.masks, dtype=bool)
            if self.masks.ndim != 3 or len(self.masks) != n:
                raise ValueError(f"Detections2D: masks shape {self.masks.shape} for {n} boxes")

    def __len__(self) -> int:
        return len(self.xyxy)

    def __getitem__(self, index: int | slice | np.ndarray | list[int]) -> Detections2D:
        idx = np.arange(len(self))[index]
        idx = np.atleast_1d(idx)
        return Detections2D(
            self.xyxy[idx],
            self.scores[idx],
            [self.labels[i] for i in idx],
            None if self.masks is None else self.masks[idx],
        )

    @classmethod
    def empty(cls) -> Detections2D:
        return cls()

    @property
    def area(self) -> np.ndarray:
        """(N,) box areas in square pixels."""
        wh = np.clip(self.xyxy[:, 2:] - self.xyxy[:, :2], 0, None)
        return wh[:, 0] * wh[:, 1]

    @property
    def centers(self) -> np.ndarray:
        """(N, 2) box centres (u, v)."""
        return (self.xyxy[:, :2] + self.xyxy[:, 2:]) / 2

    def filter(self, keep: np.ndarray) -> Detections2D:
        """Subset by an (N,) bool mask."""
        return self[np.nonzero(np.asarray(keep, bool))[0]]


def box_iou_2d(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, M) IoU between (N, 4) and (M, 4) xyxy boxes."""
    a = np.asarray(a, np.float64).reshape(-1, 4)
    b = np.asarray(b, np.float64).reshape(-1, 4)
    lo = np.maximum(a[:, None, :2], b[None, :, :2])
    hi = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.prod(np.clip(hi - lo, 0, None), axis=2)
    area_a = np.prod(np.clip(a[:, 2:] - a[:, :2], 0, None), axis=1)
    area_b = np.prod(np.clip(b[:, 2:] - b[:, :2], 0, None), axis=1)
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)
