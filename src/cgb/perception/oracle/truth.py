"""The oracle's one channel to the instance layer of a frame.

Every oracle module reads a frame's instance-id image through
``require_truth(frame)`` and nothing else. Frames a method hands over carry
none themselves: the environment filed their instance image with the
evaluator's channel (``cgb.env.truth``), which this function reads, so that
how the oracle obtains it changes in this one place.
"""

from __future__ import annotations

import numpy as np

from cgb.env.truth import truth_of
from cgb.frame import Frame


def require_truth(frame: Frame) -> np.ndarray:
    """(H, W) integer objectId image of ``frame`` (0 = unlabelled), or a clear error."""
    truth = truth_of(frame)
    if truth is None:
        raise ValueError(
            f"oracle perception: frame {frame.frame_id} of scan {frame.scan_id!r} has no instance image "
            "(only frames from env.observe / env.memory, or frames with Frame.truth, can be judged)"
        )
    return truth
