"""Scoring an episode from the numbers a method returns, never from its objects.

``answer_box(prediction, submitted)`` checks what ``Method.run`` returned and
gives the box to score: a fresh ``Box3D`` built from the centre and size of
the prediction's box (else of the box given to ``env.submit``), or None for no
answer. ``iou_of(box, gt)`` is its IoU with the ground truth, checked to be a
finite number in [0, 1]. Anything a method returns that cannot be scored (not
a ``Prediction``, a box that is not a ``Box3D``, non-finite numbers, a negative
size) raises ``InvalidAnswer``, which fails the sample with that reason. A box
with a zero side is an answer with no volume: it scores IoU 0.
"""

from __future__ import annotations

import math
from typing import Any

from cgb.geometry import Box3D, InvalidBox, iou_3d, scored_box


class InvalidAnswer(ValueError):
    """What a method returned cannot be scored (the message says what and why)."""


def answer_box(prediction: Any, submitted: Box3D | None = None) -> Box3D | None:
    """The box to score: the prediction's box, else the submitted one, as a fresh ``Box3D``."""
    from cgb.methods.base import Prediction, Trace

    if not isinstance(prediction, Prediction):
        kind = type(prediction)
        raise InvalidAnswer(f"the method returned a {kind.__module__}.{kind.__qualname__}, "
                            "not a cgb.methods.base.Prediction")
    if not isinstance(prediction.trace, Trace):
        raise InvalidAnswer(f"the prediction's trace is a {type(prediction.trace).__qualname__}, "
                            "not a cgb.methods.base.Trace")
    try:
        return scored_box(prediction.box if prediction.box is not None else submitted)
    except InvalidBox as e:
        raise InvalidAnswer(str(e)) from None


def iou_of(box: Box3D | None, gt: Box3D) -> float:
    """IoU of a scored box (None: 0) with the ground-truth box; a finite number in [0, 1]."""
    if box is None:
        return 0.0
    iou = iou_3d(scored_box(box), scored_box(gt))  # type: ignore[arg-type]
    if not (math.isfinite(iou) and 0.0 <= iou <= 1.0):
        raise InvalidAnswer(f"IoU {iou} of box {box.to_list()} is not a number in [0, 1]")
    return iou
