"""Observations whose pixels may be dropped and drawn again: ``Renderer.render_lazy``.

An episode keeps every view it took (its trajectory, the frames its trace
names), and at 1296x968 one view is 11 MB: an MCG episode of 70 views holds
0.8 GB, sixteen episodes in flight in one worker ten times that. A lazily
kept view puts its pixels in one byte-bounded cache per process
(``CGB_RENDER_CACHE_MB``, default 256); a view whose pixels fell out is drawn
again from its pose when next looked at. The renderer is deterministic, so the
pixels are bit-identical; a redraw costs one render and needs the renderer
alive (an episode holds a lease on it, ``cgb.run.worker_cache``).

The instance image is not cached with the pixels: each view keeps it run-length
coded (tens of kB at 1296x968, an image of a few dozen flat regions), so the
evaluator's reads at the end of an episode (diagnostics, long after sixteen
episodes in flight pushed the view's pixels out) decode it in under a
millisecond instead of drawing the view again. An image that codes no smaller
than 16-bit pixels is cached with them instead.
"""

from __future__ import annotations

import itertools
from typing import Any, Protocol

import numpy as np

from cgb.frame import Frame
from cgb.geometry import Pose
from cgb.lazyframe import ByteLRU, LazyFrame, budget_from_env


class Drawer(Protocol):
    """What a lazily kept view needs of its renderer (``cgb.render.renderer.Renderer``)."""

    @property
    def scan(self) -> Any: ...

    @property
    def released(self) -> bool: ...

    def render(self, pose: Pose, frame_id: int = -1) -> Frame: ...

DRAWN = ByteLRU(budget_from_env("CGB_RENDER_CACHE_MB", 256))
"""The process's cache of rendered pixels (instance ids kept in 16 bits when they fit)."""

_TOKENS = itertools.count()


class RenderedFrame(LazyFrame):
    """A rendered view whose pixels live in ``DRAWN`` and are drawn again when dropped."""


class Runs:
    """A 2-D integer image as runs along its rows (row-major): where each run starts, its value."""

    def __init__(self, image: np.ndarray) -> None:
        flat = image.ravel()
        starts = np.flatnonzero(flat[1:] != flat[:-1]) + 1
        self.shape, self.dtype = image.shape, image.dtype
        head = [0] if flat.size else []
        self.starts = np.concatenate([head, starts]).astype(np.int32 if flat.size < 2**31 else np.int64)
        self.values = flat[self.starts]

    @property
    def nbytes(self) -> int:
        return self.starts.nbytes + self.values.nbytes

    def decode(self) -> np.ndarray:
        lengths = np.diff(self.starts, append=int(np.prod(self.shape)))
        return np.repeat(self.values, lengths).reshape(self.shape)


class _Drawn:
    """One view: its renderer and pose, where its pixels sit in the cache, its instance image coded."""

    def __init__(self, renderer: Drawer, pose: Pose) -> None:
        self.renderer, self.pose, self.token = renderer, pose, next(_TOKENS)
        self.runs: Runs | None = None
        self._coded = False  # coding was tried (a redraw gives the same image: not again)

    def keep(self, frame: Frame) -> None:
        truth = frame.truth
        if truth is not None and not self._coded:
            self._coded = True
            runs = Runs(truth)
            if runs.nbytes < truth.size * 2:
                self.runs = runs
        if self.runs is not None:
            truth = None  # decoded from the runs, never drawn again for it
        elif truth is not None and truth.size and 0 <= int(truth.min()) and int(truth.max()) < 2**16:
            truth = truth.astype(np.uint16)
        for name, a in (("rgb", frame.rgb), ("depth", frame.depth), ("truth", truth)):
            if a is not None:
                DRAWN.put((self.token, name), a)

    def _redraw(self, name: str) -> np.ndarray:
        if self.renderer.released:
            raise RuntimeError(f"view of scan {self.renderer.scan.id!r} at {self.pose}: its pixels were dropped "
                               "from the cache and its renderer is released")
        self.keep(self.renderer.render(self.pose))
        hit = DRAWN.peek((self.token, name))
        assert hit is not None
        return hit

    def layer(self, name: str) -> np.ndarray:
        if name == "truth" and self.runs is not None:
            return self.runs.decode()
        a = DRAWN.get((self.token, name), lambda: self._redraw(name))
        return a.astype(np.int32) if name == "truth" and a.dtype != np.int32 else a


def render_lazy(renderer: Drawer, pose: Pose, frame_id: int = -1) -> RenderedFrame:
    """Render ``pose`` now and return the view as a ``RenderedFrame`` (with its instance image)."""
    f = renderer.render(pose, frame_id)
    source = _Drawn(renderer, f.pose)
    source.keep(f)
    return RenderedFrame(source, f.pose, f.intrinsics, frame_id, f.scan_id)
