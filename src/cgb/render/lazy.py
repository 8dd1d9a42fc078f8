"""Observations whose pixels may be dropped and drawn again: ``Renderer.render_lazy``.

An episode keeps every view it took (its trajectory, the frames its trace
names), and at 1296x968 one view is 11 MB: an MCG episode of 70 views holds
0.8 GB, sixteen episodes in flight in one worker ten times that. A lazily
kept view puts its pixels in one byte-bounded cache per process
(``CGB_RENDER_CACHE_MB``, default 256); a view whose pixels fell out is drawn
again from its pose when next looked at. The renderer is deterministic, so the
pixels are bit-identical; a redraw costs one render and needs the renderer
alive (an episode holds a lease on it, ``cgb.eval.worker_cache``).
"""

from __future__ import annotations

import itertools
from typing import TYPE_CHECKING

import numpy as np

from cgb.geometry import Pose
from cgb.lazyframe import ByteLRU, LazyFrame, budget_from_env

if TYPE_CHECKING:
    from cgb.frame import Frame
    from cgb.render.renderer import Renderer

DRAWN = ByteLRU(budget_from_env("CGB_RENDER_CACHE_MB", 256))
"""The process's cache of rendered pixels (instance ids kept in 16 bits when they fit)."""

_TOKENS = itertools.count()


class RenderedFrame(LazyFrame):
    """A rendered view whose pixels live in ``DRAWN`` and are drawn again when dropped."""


class _Drawn:
    """One view: its renderer and pose, and where its pixels sit in the cache."""

    def __init__(self, renderer: Renderer, pose: Pose) -> None:
        self.renderer, self.pose, self.token = renderer, pose, next(_TOKENS)

    def keep(self, frame: Frame) -> None:
        truth = frame.truth
        if truth is not None and truth.size and 0 <= int(truth.min()) and int(truth.max()) < 2**16:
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
        a = DRAWN.get((self.token, name), lambda: self._redraw(name))
        return a.astype(np.int32) if name == "truth" and a.dtype != np.int32 else a


def render_lazy(renderer: Renderer, pose: Pose, frame_id: int = -1) -> RenderedFrame:
    """Render ``pose`` now and return the view as a ``RenderedFrame`` (with its instance image)."""
    f = renderer.render(pose, frame_id)
    source = _Drawn(renderer, f.pose)
    source.keep(f)
    return RenderedFrame(source, f.pose, f.intrinsics, frame_id, f.scan_id)
