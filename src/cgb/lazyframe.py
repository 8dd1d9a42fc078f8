"""Frames whose images are produced on first access, and the byte-bounded cache they share.

A ``LazyFrame`` is a ``Frame`` (pose, camera, ids known) whose ``rgb``,
``depth`` and ``truth`` come from a *source* when read: a memory folder
decoding its files (``cgb.memory.reader``) or a renderer drawing the
pose again (``cgb.render.lazy``). The source sits in a table of this module,
not in the frame's attributes, so a method handed a frame without its instance
image cannot reach it. Sources put what they produce in a ``ByteLRU``, so an
episode (or sixteen of them in one process) holds a bounded amount of pixels
however many frames it keeps.
"""

from __future__ import annotations

import os
import threading
import weakref
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Any, Protocol

import numpy as np

from cgb.frame import Frame
from cgb.geometry import Intrinsics, Pose

LAYERS = ("rgb", "depth", "truth")


def budget_from_env(name: str, default_mb: float) -> int:
    """Bytes from the environment variable ``name`` (megabytes), else ``default_mb``."""
    try:
        mb = float(os.environ.get(name, default_mb))
    except ValueError:
        mb = default_mb
    return int(max(mb, 1.0) * 2**20)


class ByteLRU:
    """Arrays by key, least recently used dropped beyond ``budget`` bytes; one ``make`` per key at a time.

    Arrays handed out are read-only (shared by every reader). Thread-safe.
    """

    def __init__(self, budget: int) -> None:
        self.budget = budget
        self.used = 0
        self._items: OrderedDict[Hashable, np.ndarray] = OrderedDict()
        self._lock = threading.Lock()
        self._busy: dict[Hashable, threading.Event] = {}

    def peek(self, key: Hashable) -> np.ndarray | None:
        with self._lock:
            hit = self._items.get(key)
            if hit is not None:
                self._items.move_to_end(key)
            return hit

    def put(self, key: Hashable, value: np.ndarray) -> np.ndarray:
        value.setflags(write=False)
        with self._lock:
            old = self._items.pop(key, None)
            if old is not None:
                self.used -= old.nbytes
            self._items[key] = value
            self.used += value.nbytes
            while self.used > self.budget and len(self._items) > 1:
                _, gone = self._items.popitem(last=False)
                self.used -= gone.nbytes
        return value

    def get(self, key: Hashable, make: Callable[[], np.ndarray]) -> np.ndarray:
        while True:
            with self._lock:
                hit = self._items.get(key)
                if hit is not None:
                    self._items.move_to_end(key)
                    return hit
                ev = self._busy.get(key)
                if ev is None:
                    ev = self._busy[key] = threading.Event()
                    break
            ev.wait()
        try:
            value = make()
        finally:
            with self._lock:
                del self._busy[key]
            ev.set()
        with self._lock:
            hit = self._items.get(key)
        return hit if hit is not None else self.put(key, value)

    def clear(self) -> None:
        with self._lock:
            self._items.clear()
            self.used = 0


class Source(Protocol):
    """Where a lazy frame's images come from."""

    def layer(self, name: str) -> np.ndarray:
        """``rgb`` (H, W, 3) uint8, ``depth`` (H, W) float32 metres or ``truth`` (H, W) int32."""
        ...


_SOURCES: weakref.WeakKeyDictionary[Frame, tuple[Any, bool]] = weakref.WeakKeyDictionary()


class LazyFrame(Frame):
    """A ``Frame`` whose images are read from its source on each access (sources cache them)."""

    def __init__(self, source: Any, pose: Pose, intrinsics: Intrinsics, frame_id: int, scan_id: str,
                 *, with_truth: bool = True) -> None:  # no arrays yet: not Frame.__init__
        self.pose = pose
        self.intrinsics = intrinsics
        self.frame_id = int(frame_id)
        self.scan_id = scan_id
        _SOURCES[self] = (source, with_truth)

    @property  # type: ignore[override]
    def rgb(self) -> np.ndarray:
        return _SOURCES[self][0].layer("rgb")

    @property  # type: ignore[override]
    def depth(self) -> np.ndarray:
        return _SOURCES[self][0].layer("depth")

    @property  # type: ignore[override]
    def truth(self) -> np.ndarray | None:
        source, with_truth = _SOURCES[self]
        return source.layer("truth") if with_truth else None

    def _copy(self, source: Any = None, *, intrinsics: Intrinsics | None = None, with_truth: bool = True,
              frame_id: int | None = None, pose: Pose | None = None) -> LazyFrame:
        own, had_truth = _SOURCES[self]
        return type(self)(own if source is None else source, self.pose if pose is None else pose,
                          self.intrinsics if intrinsics is None else intrinsics,
                          self.frame_id if frame_id is None else frame_id, self.scan_id,
                          with_truth=had_truth and with_truth)  # a copy never gains the instance image

    def without_truth(self) -> LazyFrame:
        """The same lazy frame without the instance image (what a method may hold)."""
        return self._copy(with_truth=False)

    def at(self, frame_id: int, pose: Pose) -> LazyFrame:
        """The same images under another frame id and pose (e.g. an observation served from storage)."""
        return self._copy(frame_id=frame_id, pose=pose)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(scan={self.scan_id!r}, frame_id={self.frame_id})"


def source_of(frame: Frame) -> Any | None:
    """Evaluator side: the source behind a lazy frame (None for any other frame)."""
    entry = _SOURCES.get(frame)
    return None if entry is None else entry[0]


def content_key(frame: Frame) -> Hashable | None:
    """Evaluator side: an identity of a lazy frame's pixels, equal for every frame showing the
    same stored images (e.g. one memory frame handed to two episodes), else None.

    For caches of what is computed from the pixels alone; the pose is not part of it.
    """
    key = getattr(source_of(frame), "key", None)
    return None if key is None else (key, frame.scan_id, frame.intrinsics.shape)


def truth_loader(frame: Frame) -> Callable[[], np.ndarray]:
    """Evaluator side: a function reading a lazy frame's instance image (also one handed out
    without it). It holds the source, not the frame."""
    source = _SOURCES[frame][0]
    return lambda: source.layer("truth")
