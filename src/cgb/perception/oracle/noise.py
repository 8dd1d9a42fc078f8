"""Seeded noise for the oracle perception: presets ``none`` and ``paper``.

Every random decision draws from a generator seeded by the backend's ``seed``
and a stable hash of the question's content (classes, query, frame ids and
poses), never from call order: the same question gets the same answer under
the same seed, whatever was asked before.

The ``paper`` preset is set so that the module success rates of a method run
with it land near the ones the paper measured for GPT-4.1 + GroundingDINO +
SAM on 50 samples (REFERENCE.md, "Module success"), counted the paper's way
in the pipeline (``benchmarks/oracle_rates.py`` measures them on synthetic
rooms):

- detection 89% ("a box lies on the target in the chosen image"):
  ``miss_rate`` 0.08; the noiseless oracle already loses ~4% there (objects
  below the visibility minimum, boxes the methods drop as too large);
- box choice 96%: ``box_choice_error`` 0.10 per box-choice question. Methods
  ask only when the detector returns several boxes, which happens in about 40%
  of the paper's samples (its share of samples with distractors), so ~96%
  overall; rooms with fewer look-alikes measure higher;
- VLM image choice 80% ("the chosen image shows the target"):
  ``image_choice_error`` 0.20 per image-choice question, the wrong pick
  preferring images that do not show the chosen instance.

The other knobs (false positives, box jitter, mask bleed, Compare flips) have
no published number; their values are our estimates of a real detector /
segmenter / VLM.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, fields

import numpy as np

from cgb.frame import Frame

#: Image width the pixel-valued knobs refer to (ScanNet colour camera).
REFERENCE_WIDTH = 1296


@dataclass(frozen=True)
class NoiseModel:
    """Rates and magnitudes of the oracle's perception errors (all 0 = exact)."""

    name: str = "custom"
    """Preset name, recorded in the backend's ``name``."""
    miss_rate: float = 0.0
    """Probability that the detector drops a true instance."""
    false_positive_rate: float = 0.0
    """Expected false boxes per phrase and detect call (another visible object, mislabelled)."""
    box_jitter_px: float = 0.0
    """Std of Gaussian noise on each box coordinate, pixels at 1296 px image width."""
    mask_bleed_px: int = 0
    """Segmenter masks are dilated by this many pixels (at 1296 px width) into their surroundings."""
    mask_erode_px: int = 0
    """Segmenter masks are eroded by this many pixels (at 1296 px width) before bleeding."""
    image_choice_error: float = 0.0
    """Probability that an image choice returns another image than the oracle's pick."""
    box_choice_error: float = 0.0
    """Probability that a box choice returns another box than the oracle's pick."""
    compare_flip_rate: float = 0.0
    """Probability that a Compare answer is flipped."""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name != "name" and (not np.isfinite(v) or v < 0):
                raise ValueError(
                    f"NoiseModel: field {f.name!r} must be a finite value >= 0, got {v!r}"
                )
        for rate in ("miss_rate", "image_choice_error", "box_choice_error", "compare_flip_rate"):
            if getattr(self, rate) > 1:
                raise ValueError(
                    f"NoiseModel: field {rate!r} is a probability, got {getattr(self, rate)}"
                )

    @property
    def exact(self) -> bool:
        """True when the model adds no noise at all."""
        return all(getattr(self, f.name) == 0 for f in fields(self) if f.name != "name")

    def pixels(self, value: float, width: int) -> float:
        """A pixel magnitude given at 1296 px width, scaled to an image ``width`` px wide."""
        return value * width / REFERENCE_WIDTH


PRESETS: dict[str, NoiseModel] = {
    "none": NoiseModel(name="none"),
    "paper": NoiseModel(
        name="paper",
        miss_rate=0.08,
        false_positive_rate=0.10,
        box_jitter_px=6.0,
        mask_bleed_px=4,
        mask_erode_px=0,
        image_choice_error=0.20,
        box_choice_error=0.10,
        compare_flip_rate=0.05,
    ),
}


def resolve_noise(noise: str | NoiseModel) -> NoiseModel:
    """A preset by name, or the given model."""
    if isinstance(noise, NoiseModel):
        return noise
    try:
        return PRESETS[noise]
    except KeyError:
        raise ValueError(
            f"unknown noise preset {noise!r}; choose one of {sorted(PRESETS)}"
        ) from None


def frame_key(frame: Frame) -> str:
    """A stable description of a frame for seeding: scan, frame id, pose and size."""
    pose = hashlib.blake2b(np.round(frame.pose.matrix, 6).tobytes(), digest_size=8).hexdigest()
    return f"{frame.scan_id}|{frame.frame_id}|{frame.shape}|{pose}"


def question_rng(seed: int, *parts: object) -> np.random.Generator:
    """A generator seeded by ``seed`` and a stable hash of ``parts`` (str() of each)."""
    h = hashlib.blake2b(digest_size=16)
    for p in parts:
        h.update(str(p).encode())
        h.update(b"\x1f")
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, int.from_bytes(h.digest()[:8], "little")])
