"""``preview(frame)``: a frame at a quarter of its resolution, for quick looks over many frames.

Running a detector over every memory frame (pre-selection) or estimating free
space from all their depth needs neither full images nor their decoding: the
preview keeps every ``PREVIEW_STRIDE``-th pixel in each direction (the middle
pixel of each block, never a blend, so depth and instance ids stay exact) with
the matching camera. A memory frame's preview comes from its folder's
thumbnails (``cgb.memory.reader``) and decodes nothing else; any
other frame is subsampled. The preview is sealed like its source: if the
evaluator's channel holds the source's instance image, it holds the preview's
too (the oracle can judge it), and a method still reads none.
"""

from __future__ import annotations

import weakref

from cgb.frame import Frame
from cgb.lazyframe import truth_loader
from cgb.memory.index import PREVIEW_STRIDE, preview_intrinsics, subsample
from cgb.memory.reader import MemoryFrame
from cgb.truth import file_truth, has_truth, truth_of

__all__ = ["PREVIEW_STRIDE", "preview", "preview_intrinsics", "subsample"]

_PREVIEWS: weakref.WeakKeyDictionary[Frame, Frame] = weakref.WeakKeyDictionary()


def preview(frame: Frame) -> Frame:
    """``frame`` at 1/``PREVIEW_STRIDE`` resolution (same pose, id and scan; camera scaled)."""
    hit = _PREVIEWS.get(frame)
    if hit is not None:
        return hit
    if isinstance(frame, MemoryFrame):
        small = frame.preview(PREVIEW_STRIDE)
        if small.truth is None:  # handed out without it: the channel gets the thumbnail's
            file_truth(small, truth_loader(small))
    else:
        s = PREVIEW_STRIDE
        own = frame.truth
        small = Frame(subsample(frame.rgb, s), subsample(frame.depth, s), frame.pose,
                      preview_intrinsics(frame.intrinsics, s), None if own is None else subsample(own, s),
                      frame.frame_id, frame.scan_id)
        if own is None and has_truth(frame):
            ref = weakref.ref(frame)  # not the frame itself: the channel must not keep it alive
            file_truth(small, lambda: subsample(truth_of(ref()), s))
    _PREVIEWS[frame] = small
    return small
