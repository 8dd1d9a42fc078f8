"""``Frame``: one RGB-D observation (rendered, remembered or real) with its camera."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cgb.geometry import Intrinsics, Pose


@dataclass(eq=False)
class Frame:
    """An RGB-D image with its pose and intrinsics.

    ``truth`` is the instance-id image, carried only on the evaluator's side
    (the renderer, the memory store, benchmark building). Frames handed to a
    method are sealed (``cgb.truth.seal``): ``truth`` is None and the
    image is filed with the evaluator's channel, which only the oracle
    perception and the evaluator's diagnostics read.
    """

    rgb: np.ndarray
    """(H, W, 3) uint8 RGB."""
    depth: np.ndarray
    """(H, W) float32 metres along the optical axis, 0 = no hit."""
    pose: Pose
    """Camera-to-world pose in the standardized frame."""
    intrinsics: Intrinsics
    """Pinhole intrinsics matching the image size."""
    truth: np.ndarray | None = None
    """(H, W) int32 objectId per pixel, 0 = unlabelled / background."""
    frame_id: int = -1
    """Index of the frame in its source (memory frame number, observation number)."""
    scan_id: str = ""
    """Scan the frame shows."""

    def __post_init__(self) -> None:
        h, w = self.intrinsics.height, self.intrinsics.width
        if self.rgb.shape != (h, w, 3):
            raise ValueError(f"Frame: rgb shape {self.rgb.shape} != {(h, w, 3)}")
        if self.depth.shape != (h, w):
            raise ValueError(f"Frame: depth shape {self.depth.shape} != {(h, w)}")
        if self.truth is not None and self.truth.shape != (h, w):
            raise ValueError(f"Frame: truth shape {self.truth.shape} != {(h, w)}")

    @property
    def shape(self) -> tuple[int, int]:
        """(height, width)."""
        return self.intrinsics.shape

    def without_truth(self) -> Frame:
        """A copy that carries no instance-id image."""
        return Frame(self.rgb, self.depth, self.pose, self.intrinsics, None, self.frame_id, self.scan_id)
