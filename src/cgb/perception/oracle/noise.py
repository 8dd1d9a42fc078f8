"""Seeded errors of the oracle perception: presets ``none``, ``paper`` and ``vlm``.

Every judgement the oracle makes can be wrong with a probability

    p = sigmoid(logit(base) + sum_i w_i * f_i(difficulty))

where ``base`` is the error rate of an easy case (one of ``miss_rate``,
``image_choice_error``, ``box_choice_error``, ``compare_flip_rate``) and the
difficulty features ``f_i`` (``Difficulty.features``) are 0 for an easy case
and grow with:

- ``margin``: exp(-margin / ``margin_scale_m``), the relational margin in
  metres between the best and the second-best candidate (0 without a
  competitor in view);
- ``visibility``: 1 - the target's estimated visible fraction (truncation,
  occlusion);
- ``size``: log2(``size_ref_px`` / size) when the target is smaller than
  ``size_ref_px`` (square root of its mask area in the image as shown, after
  stitching and image detail);
- ``distractors``: log2(1 + same-class objects in view besides it);
- ``views``: log2 of the number of images the choice is among;
- ``low_detail``: 1 for ``detail=low``;
- ``darkness``: 1 - brightness / 0.12 below a mean luminance of 0.12;
- ``contrast``: 1 - contrast / 0.05 below a luminance step of 0.05 across its
  outline (blur and fog lower it).

``none``: nothing is ever wrong. ``paper``: flat rates (every weight 0), the
continuity preset. ``vlm``: the difficulty-aware model; its weights are set
by hand (``VLM_WEIGHTS``) and only its base rates are fitted, at the module
level, so that MCG's image choice, detection and box choice land near the
paper's 80 / 89 / 96 % (``benchmarks/oracle_rates.py``, ``docs/oracle.md``).

Every random decision draws from a generator seeded by the backend's ``seed``
and a stable hash of the question's content (classes, query, frame ids and
poses, ``repeat``), never from call order: one draw decides whether a
question's answer is wrong, later draws of the same generator how.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable
from dataclasses import dataclass, fields, replace

import numpy as np

from cgb.frame import Frame

#: Image width the pixel-valued knobs refer to (ScanNet colour camera).
REFERENCE_WIDTH = 1296

_RATES = ("miss_rate", "image_choice_error", "box_choice_error", "compare_flip_rate")


@dataclass(frozen=True)
class Difficulty:
    """How hard one judgement is, from the images it is made on."""

    margin_m: float | None = None
    """Relational margin between the best and second-best candidate, metres (None: no competitor)."""
    visible_fraction: float = 1.0
    """Estimated share of the target the image shows, 0..1."""
    size_px: float = math.inf
    """Square root of the target's mask area in the image as shown, pixels."""
    distractors: int = 0
    """Same-class objects in view besides the target."""
    views: int = 1
    """Number of images the choice is made among."""
    low_detail: bool = False
    """The images are sent with ``detail=low``."""
    brightness: float = 1.0
    """Mean luminance of the target's pixels, 0..1."""
    contrast: float = 1.0
    """Mean luminance step across the target's outline, 0..1."""


@dataclass(frozen=True)
class NoiseModel:
    """Rates and magnitudes of the oracle's perception errors (all 0 = exact)."""

    name: str = "custom"
    """Preset name, recorded in the backend's ``name``."""
    miss_rate: float = 0.0
    """Probability that the detector drops a true instance (easy case)."""
    false_positive_rate: float = 0.0
    """Expected false boxes per phrase and detect call (another visible object, mislabelled)."""
    box_jitter_px: float = 0.0
    """Std of Gaussian noise on each box coordinate, pixels at 1296 px image width."""
    mask_bleed_px: int = 0
    """Segmenter masks are dilated by 0..2x this many pixels (at 1296 px width)."""
    mask_erode_px: int = 0
    """Segmenter masks are eroded by this many pixels (at 1296 px width) before bleeding."""
    image_choice_error: float = 0.0
    """Probability that an image choice names another image than the oracle's pick (easy case)."""
    box_choice_error: float = 0.0
    """Probability that a box choice names another box than the oracle's pick (easy case)."""
    compare_flip_rate: float = 0.0
    """Probability that a Compare answer is flipped (easy case)."""
    margin_weight: float = 0.0
    margin_scale_m: float = 0.25
    """Margin (metres) at which the margin feature has fallen to 1/e."""
    visibility_weight: float = 0.0
    size_weight: float = 0.0
    size_ref_px: float = 48.0
    """Targets at least this large (sqrt of mask area, pixels as shown) add no size difficulty."""
    distractor_weight: float = 0.0
    views_weight: float = 0.0
    low_detail_weight: float = 0.0
    darkness_weight: float = 0.0
    contrast_weight: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name != "name" and (not np.isfinite(v) or v < 0):
                raise ValueError(f"NoiseModel: field {f.name!r} must be a finite value >= 0, got {v!r}")
        for rate in _RATES:
            if getattr(self, rate) > 1:
                raise ValueError(f"NoiseModel: field {rate!r} is a probability, got {getattr(self, rate)}")
        if self.margin_scale_m <= 0 or self.size_ref_px <= 0:
            raise ValueError("NoiseModel: margin_scale_m and size_ref_px must be > 0")

    @property
    def exact(self) -> bool:
        """True when the model adds no noise at all."""
        zero = ("miss_rate", "false_positive_rate", "box_jitter_px", "mask_bleed_px", "mask_erode_px",
                "image_choice_error", "box_choice_error", "compare_flip_rate")
        return all(getattr(self, f) == 0 for f in zero)

    @property
    def difficulty_aware(self) -> bool:
        return any(getattr(self, f.name) for f in fields(self) if f.name.endswith("_weight"))

    def pixels(self, value: float, width: int) -> float:
        """A pixel magnitude given at 1296 px width, scaled to an image ``width`` px wide."""
        return value * width / REFERENCE_WIDTH

    def features(self, d: Difficulty) -> dict[str, float]:
        """The difficulty features of ``d`` (0 for an easy case)."""
        return {
            "margin": 0.0 if d.margin_m is None else math.exp(-max(0.0, d.margin_m) / self.margin_scale_m),
            "visibility": float(np.clip(1.0 - d.visible_fraction, 0.0, 1.0)),
            "size": 0.0 if d.size_px >= self.size_ref_px else math.log2(self.size_ref_px / max(d.size_px, 1e-3)),
            "distractor": math.log2(1 + max(0, d.distractors)),
            "views": math.log2(max(1, d.views)),
            "low_detail": float(d.low_detail),
            "darkness": max(0.0, 1.0 - d.brightness / 0.12),
            "contrast": max(0.0, 1.0 - d.contrast / 0.05),
        }

    def error_probability(self, base: float, d: Difficulty | None = None) -> float:
        """``sigmoid(logit(base) + sum w_i f_i(d))``; ``base`` itself for a flat model or ``d=None``."""
        if base <= 0 or base >= 1 or d is None or not self.difficulty_aware:
            return float(np.clip(base, 0.0, 1.0))
        z = math.log(base / (1 - base))
        for name, value in self.features(d).items():
            z += getattr(self, f"{name}_weight") * value
        return 1.0 / (1.0 + math.exp(-z))


#: Weights of the difficulty features in the ``vlm`` preset (set by hand, never fitted).
VLM_WEIGHTS = dict(
    margin_weight=1.5, margin_scale_m=0.25, visibility_weight=1.5, size_weight=0.8, size_ref_px=48.0,
    distractor_weight=0.5, views_weight=0.25, low_detail_weight=0.8, darkness_weight=1.0,
    contrast_weight=1.0,
)

PRESETS: dict[str, NoiseModel] = {
    "none": NoiseModel(name="none"),
    "paper": NoiseModel(
        name="paper", miss_rate=0.08, false_positive_rate=0.10, box_jitter_px=6.0, mask_bleed_px=4,
        image_choice_error=0.20, box_choice_error=0.10, compare_flip_rate=0.05,
    ),
    "vlm": NoiseModel(
        name="vlm", miss_rate=0.087, false_positive_rate=0.10, box_jitter_px=6.0, mask_bleed_px=4,
        image_choice_error=0.063, box_choice_error=0.033, compare_flip_rate=0.03, **VLM_WEIGHTS,
    ),
}


def resolve_noise(noise: str | NoiseModel) -> NoiseModel:
    """A preset by name, or the given model."""
    if isinstance(noise, NoiseModel):
        return noise
    try:
        return PRESETS[noise]
    except KeyError:
        raise ValueError(f"unknown noise preset {noise!r}; choose one of {sorted(PRESETS)}") from None


def with_rates(model: NoiseModel, **rates: float) -> NoiseModel:
    """A copy of ``model`` with other base rates (calibration)."""
    return replace(model, **rates)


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


class LazyRng:
    """A generator made by ``make()`` on its first draw: a detector asked about ~300 memory
    views per episode draws nothing when no rate applies (hashing and seeding took 90 us)."""

    def __init__(self, make: Callable[[], np.random.Generator]) -> None:
        self._make = make
        self._rng: np.random.Generator | None = None

    def __getattr__(self, name: str) -> object:
        if self._rng is None:
            self._rng = self._make()
        return getattr(self._rng, name)
