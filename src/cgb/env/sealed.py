"""Method-facing stand-ins for the perception backends: ``seal_perception(perception)``.

A method calls ``perception.vlm.ask``, ``perception.detector.detect`` and
``perception.segmenter.segment``; the backends behind them may hold what a
method must not read (the oracle's label map of every instance in both
scans, its noise seeds). The stand-ins carry only the backend's ``name``
and forward those three calls; the backend itself sits in a table of this
module keyed by the stand-in.
"""

from __future__ import annotations

import weakref
from typing import Any

import numpy as np

from cgb.frame import Frame
from cgb.perception.base import Perception
from cgb.perception.detections import Detections2D
from cgb.perception.questions import A, Question

_BEHIND: weakref.WeakKeyDictionary[Any, Any] = weakref.WeakKeyDictionary()


class _Sealed:
    __slots__ = ("__weakref__", "_name")

    def __init__(self, backend: Any) -> None:
        _BEHIND[self] = backend
        object.__setattr__(self, "_name", str(backend.name))

    @property
    def name(self) -> str:
        """The backend's name, as recorded with every result."""
        return self._name

    def __setattr__(self, key: str, value: Any) -> None:
        raise AttributeError(f"{type(self).__name__} is read-only")

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self._name!r})"


class SealedVLM(_Sealed):
    """A vision-language model as a method sees it: ``name`` and ``ask``."""

    __slots__ = ()

    def ask(self, question: Question[A]) -> A:
        return _BEHIND[self].ask(question)


class SealedDetector(_Sealed):
    """A detector as a method sees it: ``name`` and ``detect``."""

    __slots__ = ()

    def detect(self, frame: Frame, phrases: list[str]) -> Detections2D:
        return _BEHIND[self].detect(frame, phrases)


class SealedSegmenter(_Sealed):
    """A segmenter as a method sees it: ``name`` and ``segment``."""

    __slots__ = ()

    def segment(self, frame: Frame, box: np.ndarray, point: np.ndarray | None = None) -> np.ndarray:
        return _BEHIND[self].segment(frame, box, point)


def seal_perception(perception: Perception) -> Perception:
    """The bundle a method receives: the same backends behind read-only stand-ins."""
    if isinstance(perception.vlm, SealedVLM):
        return perception
    return Perception(
        SealedVLM(perception.vlm), SealedDetector(perception.detector), SealedSegmenter(perception.segmenter)
    )
