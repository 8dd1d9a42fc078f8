"""The evaluator's channel for the instance layer: ground truth that methods never hold.

Frames handed to a method (``GroundingEnv.observe``, ``env.memory[i]``) carry
no ``truth`` and no reference that leads to it. The environment, which
renders or reads them with their instance image, files that image here, keyed
by the method-facing frame object (weakly: the entry dies with the frame).
Two readers exist: the oracle perception (``require_truth``, its one channel
to the instance layer), which judges the frames a method hands it, and the
evaluator's measures (``with_truth``), which score a trace. The channel sits
below the environment and the perception alike: both only file and read here.

An entry is an array or a zero-argument loader (read when asked, so that
lazily read memory frames decode ``instance.png`` only when the oracle or the
evaluator asks for it; the loader's result is not kept here, so the memory
store's bounded cache decides what stays decoded). Nothing here is reachable from the attributes of a
frame, an environment or a perception bundle; a method that imports this
module to read it is cheating as plainly as one that opens the benchmark's
files, and the static check over ``cgb.methods`` forbids both for ours.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable
from typing import Any

import numpy as np

from cgb.frame import Frame
from cgb.lazyframe import LazyFrame, source_of

TruthSource = np.ndarray | Callable[[], np.ndarray]
"""(H, W) int objectId image, or a zero-argument function returning it."""

_TRUTH: weakref.WeakKeyDictionary[Frame, TruthSource] = weakref.WeakKeyDictionary()


def seal(frame: Frame, truth: TruthSource | None = None) -> Frame:
    """The method-facing copy of ``frame``: same pixels, pose and ids, no ``truth``.

    The instance image (``truth``, else ``frame.truth``) is filed for the
    copy; a frame without either is copied with nothing filed.
    """
    source = truth if truth is not None else frame.truth
    out = frame.without_truth()  # a lazily read memory frame stays lazy
    if source is not None:
        _TRUTH[out] = source
    return out


def file_truth(frame: Frame, source: TruthSource) -> None:
    """File the instance image (or its loader) of a method-facing frame made evaluator-side."""
    _TRUTH[frame] = source


def compact(truth: np.ndarray) -> TruthSource:
    """A rendered instance image kept in 16 bits when its ids fit (half the memory of an episode's
    observations), as a loader giving it back as int32."""
    if truth.size and 0 <= int(truth.min()) and int(truth.max()) < 2**16:
        small = truth.astype(np.uint16)
        return lambda: small.astype(np.int32)
    return truth


def has_truth(frame: Frame) -> bool:
    """Whether ``frame`` carries an instance image or has one filed (without reading it)."""
    return frame.truth is not None or frame in _TRUTH


def truth_of(frame: Frame) -> np.ndarray | None:
    """The instance image of ``frame``: its own ``truth``, else the filed one, else None."""
    if frame.truth is not None:
        return frame.truth
    source = _TRUTH.get(frame)
    if source is None:
        return None
    if callable(source):  # read on each call, not kept: a loader's own cache bounds the memory held
        source = np.asarray(source())
    h, w = frame.shape
    if source.shape != (h, w):
        raise ValueError(
            f"frame {frame.frame_id} of scan {frame.scan_id!r}: instance image {source.shape} != {(h, w)}"
        )
    return source


class _WithTruth:
    """A lazy frame's source with its instance image added (colour and depth still read lazily)."""

    def __init__(self, source: Any, truth: np.ndarray) -> None:
        self.source, self.truth = source, truth

    def layer(self, name: str) -> np.ndarray:
        return self.truth if name == "truth" else self.source.layer(name)


def with_truth(frame: Frame | None) -> Frame | None:
    """Evaluator side: a copy of a method-facing frame that carries its instance image.

    A lazy frame's copy stays lazy: scoring a trace reads instance images only, and
    reading colour and depth would draw again every view whose pixels were dropped.
    """
    if frame is None or frame.truth is not None:
        return frame
    truth = truth_of(frame)
    if truth is None:
        return frame
    source = source_of(frame)
    if source is not None:
        return LazyFrame(_WithTruth(source, truth), frame.pose, frame.intrinsics, frame.frame_id, frame.scan_id)
    return Frame(frame.rgb, frame.depth, frame.pose, frame.intrinsics, truth, frame.frame_id, frame.scan_id)


def require_truth(frame: Frame) -> np.ndarray:
    """The oracle's read: (H, W) integer objectId image of ``frame`` (0 = unlabelled), or a clear error."""
    truth = truth_of(frame)
    if truth is None:
        raise ValueError(
            f"oracle perception: frame {frame.frame_id} of scan {frame.scan_id!r} has no instance image "
            "(only frames from env.observe / env.memory, or frames with Frame.truth, can be judged)"
        )
    return truth
