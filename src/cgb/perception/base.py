"""Perception protocols: detector, segmenter, and the bundle a method receives."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from cgb.frame import Frame
from cgb.perception.detections import Detections2D
from cgb.perception.questions import VisionLanguageModel


@runtime_checkable
class Detector(Protocol):
    """Open-vocabulary 2D detector."""

    name: str

    def detect(self, frame: Frame, phrases: list[str]) -> Detections2D:
        """Boxes of objects matching any of ``phrases`` in ``frame`` (labels = the phrase)."""
        ...


@runtime_checkable
class Segmenter(Protocol):
    """Promptable segmenter (SAM-like)."""

    name: str

    def segment(self, frame: Frame, box: np.ndarray, point: np.ndarray | None = None) -> np.ndarray:
        """(H, W) bool mask of the object in the (4,) xyxy ``box``; ``point`` (2,) (u, v) inside it."""
        ...


@dataclass
class Perception:
    """What a method perceives with: a VLM, a detector and a segmenter."""

    vlm: VisionLanguageModel
    detector: Detector
    segmenter: Segmenter

    @property
    def name(self) -> str:
        """Names all three backends, recorded with every result (one name when all three agree)."""
        names = {self.vlm.name, self.detector.name, self.segmenter.name}
        if len(names) == 1:
            return self.vlm.name
        return f"vlm={self.vlm.name},det={self.detector.name},seg={self.segmenter.name}"
