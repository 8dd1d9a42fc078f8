"""``MemoryView``: the memory of S_p as a method sees it, sealed frames and poses only.

The memory store behind it (``cgb.memory.reader.MemoryStore``) knows its
folder on disk, and so the benchmark root, its samples and the scene root; it
also reads each frame's instance image. The view keeps the store in a table
of this module, hands out frames without ``truth`` (filed for the oracle and
the evaluator, ``cgb.truth``) and exposes nothing that names a path.
"""

from __future__ import annotations

import operator
import threading
import weakref
from collections import OrderedDict
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

from cgb.frame import Frame
from cgb.geometry import Intrinsics, Pose
from cgb.truth import seal

KEEP = 16
"""Sealed frames held strongly (the most recent), so that re-reading one returns the same object."""


@dataclass
class _Held:
    store: Any
    recent: OrderedDict[int, Frame] = field(default_factory=OrderedDict)
    alive: weakref.WeakValueDictionary[int, Frame] = field(default_factory=weakref.WeakValueDictionary)


_STORES: weakref.WeakKeyDictionary[MemoryView, _Held] = weakref.WeakKeyDictionary()
_TOKENS: weakref.WeakKeyDictionary[Any, MemoryToken] = weakref.WeakKeyDictionary()
_TOKEN_LOCK = threading.Lock()


class MemoryToken:
    """Opaque identity of one stored memory in this process; carries nothing."""

    __slots__ = ("__weakref__",)

    def __repr__(self) -> str:
        return "MemoryToken()"


def _truth_source(store: Any, i: int, frame: Frame) -> Any:
    """A loader when the store reads the instance image lazily, else the frame's own."""
    loader = getattr(store, "truth", None)
    if callable(loader):
        return lambda: loader(i)
    return frame.truth


class MemoryView:
    """Read-only frames of one scan with their poses; ``view[i]`` is the i-th frame (no ``truth``)."""

    __slots__ = ("__weakref__",)

    def __init__(self, store: Any) -> None:
        _STORES[self] = _Held(store)

    @property
    def scan_id(self) -> str:
        """The scan these frames show (S_p for ``env.memory``)."""
        store = _STORES[self].store
        return str(getattr(store, "scan_id", ""))

    @property
    def token(self) -> MemoryToken:
        """The same object for every view of one stored memory in this process (episodes on one S_p).

        For caches of what a method derives from memory alone (a free-space map): a robot
        that remembers a room computes such things once. It names nothing and opens nothing.
        """
        store = _STORES[self].store
        with _TOKEN_LOCK:
            try:
                tok = _TOKENS.get(store)
                if tok is None:
                    tok = _TOKENS[store] = MemoryToken()
            except TypeError:  # a store that cannot be weakly referenced: no sharing
                tok = MemoryToken()
        return tok

    @property
    def intrinsics(self) -> Intrinsics:
        return _STORES[self].store.intrinsics

    @property
    def poses(self) -> list[Pose]:
        """Camera-to-world pose of every frame, in order."""
        return list(_STORES[self].store.poses)

    @property
    def frame_ids(self) -> list[int]:
        """Stored frame number of every frame, in order."""
        return list(_STORES[self].store.frame_ids)

    def __len__(self) -> int:
        return len(_STORES[self].store)

    def __iter__(self) -> Iterator[Frame]:
        for i in range(len(self)):
            yield self[i]

    def __getitem__(self, i: int) -> Frame:
        held = _STORES[self]
        n = len(held.store)
        try:
            i = operator.index(i)
        except TypeError:
            raise TypeError(f"memory: frame index must be an integer, got {type(i).__name__}") from None
        if not -n <= i < n:
            raise IndexError(f"memory of scan {self.scan_id!r}: frame index {i} out of range 0..{n - 1}")
        i %= n
        frame = held.recent.get(i) or held.alive.get(i)
        if frame is None:
            raw = held.store[i]
            frame = seal(raw, _truth_source(held.store, i, raw))
            held.alive[i] = frame
        held.recent[i] = frame
        held.recent.move_to_end(i)
        while len(held.recent) > KEEP:
            held.recent.popitem(last=False)
        return frame

    def __repr__(self) -> str:
        return f"MemoryView(scan={self.scan_id!r}, frames={len(self)})"
