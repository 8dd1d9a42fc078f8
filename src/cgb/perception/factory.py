"""Build a ``Perception`` bundle from names: ``--vlm openai:gpt-4.1 --detector gdino --segmenter sam``.

Each family (VLM, detector, segmenter) has a small table mapping a backend
name to a lazily imported class and the optional packages it needs. A spec is
``name`` or ``name:ARG`` (split at the first colon): the model for
``openai:MODEL``, a local path or hub id for ``gdino:PATH`` / ``sam:PATH``.
An unknown name or a missing optional dependency is an error with the list of
names or the ``pip install`` line to run, never a silent fallback.

Oracle components perceive from ``Frame.truth`` and need the label map
``labels[scan_id][object_id] -> category``; the noise preset and seed apply
to them only.
"""

from __future__ import annotations

import importlib
import importlib.util
from dataclasses import asdict, dataclass, fields
from typing import Any

from cgb.perception.base import Perception


class PerceptionConfigError(ValueError):
    """A perception setting that names no backend, or a backend that cannot load."""


@dataclass(frozen=True)
class Backend:
    """One entry of a family's table."""

    target: str
    """``module:Class`` imported on use."""
    requires: tuple[str, ...] = ()
    """Importable top-level packages the backend needs."""
    extra: str | None = None
    """The ``pip install -e .[extra]`` that provides them."""
    arg: str | None = None
    """What ``name:ARG`` means for this backend (None = takes no argument)."""


_HF = ("torch", "transformers")
VLMS: dict[str, Backend] = {
    "oracle": Backend("cgb.perception.oracle:OracleVLM"),
    "openai": Backend("cgb.perception.openai_vlm:OpenAIVLM", ("openai",), "openai", "model"),
}
DETECTORS: dict[str, Backend] = {
    "oracle": Backend("cgb.perception.oracle:OracleDetector"),
    "gdino": Backend("cgb.perception.hf_models:GroundingDinoDetector", _HF, "hf", "model path or hub id"),
}
SEGMENTERS: dict[str, Backend] = {
    "oracle": Backend("cgb.perception.oracle:OracleSegmenter"),
    "sam": Backend("cgb.perception.hf_models:SamSegmenter", _HF, "hf", "model path or hub id"),
}
DETAILS = ("low", "high")
DEFAULT_OPENAI_MODEL = "gpt-4.1-2025-04-14"


@dataclass(frozen=True)
class PerceptionConfig:
    """Which perception a run uses; recorded in the run's ``config.json``."""

    vlm: str = "oracle"
    """``oracle`` or ``openai[:MODEL]`` (default model gpt-4.1-2025-04-14)."""
    base_url: str | None = None
    """OpenAI-compatible server URL (vLLM, Ollama, a proxy); None = api.openai.com."""
    detail: str = "high"
    """Image detail sent to the VLM: ``low`` or ``high`` (the oracle VLM sees images at that size too)."""
    detector: str = "oracle"
    """``oracle`` or ``gdino[:PATH]`` (GroundingDINO through transformers)."""
    segmenter: str = "oracle"
    """``oracle`` or ``sam[:PATH]`` (SAM through transformers)."""
    noise: str | None = None
    """Noise preset of the oracle components: ``none``, ``paper`` or ``vlm``; None = ``vlm`` when
    any component is an oracle, else ``none``."""
    cache: str | None = None
    """VLM response cache: None = the default cache file, ``off``, or a path."""
    seed: int = 0
    """Seed of the oracle noise (``build_perception(seed=...)`` overrides it)."""

    def __post_init__(self) -> None:
        if self.noise is None:
            uses_oracle = "oracle" in (_split(self.vlm)[0], _split(self.detector)[0], _split(self.segmenter)[0])
            object.__setattr__(self, "noise", "vlm" if uses_oracle else "none")

    def validate(self) -> PerceptionConfig:
        """Raise ``PerceptionConfigError`` naming the bad field; returns self for chaining."""
        for fam, spec, table in (
            ("vlm", self.vlm, VLMS), ("detector", self.detector, DETECTORS),
            ("segmenter", self.segmenter, SEGMENTERS),
        ):
            _lookup(fam, spec, table)
        if self.detail not in DETAILS:
            raise PerceptionConfigError(f"detail: must be one of {', '.join(DETAILS)}, got {self.detail!r}")
        presets = _noise_presets()
        if self.noise not in presets:
            raise PerceptionConfigError(f"noise: unknown preset {self.noise!r}; choose one of {', '.join(presets)}")
        names = (_split(self.vlm)[0], _split(self.detector)[0], _split(self.segmenter)[0])
        if self.noise != "none" and "oracle" not in names:
            raise PerceptionConfigError(
                f"noise: preset {self.noise!r} applies to oracle components only, and none is selected"
            )
        if self.base_url is not None and _split(self.vlm)[0] != "openai":
            raise PerceptionConfigError(f"base_url: only used with --vlm openai[:MODEL], not {self.vlm!r}")
        if self.cache is not None and not str(self.cache).strip():
            raise PerceptionConfigError("cache: empty path (use 'off' to disable the cache)")
        if not isinstance(self.seed, int):
            raise PerceptionConfigError(f"seed: must be an integer, got {self.seed!r}")
        return self

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PerceptionConfig:
        """From ``to_dict`` output; unknown keys are an error naming them."""
        known = {f.name for f in fields(cls)}
        extra = sorted(set(d) - known)
        if extra:
            raise PerceptionConfigError(f"perception config: unknown field(s) {', '.join(extra)}")
        return cls(**d)


def _split(spec: str) -> tuple[str, str | None]:
    name, sep, arg = str(spec).partition(":")
    return name.strip().lower(), (arg.strip() or None) if sep else None


def _lookup(family: str, spec: str, table: dict[str, Backend]) -> tuple[Backend, str | None]:
    name, arg = _split(spec)
    if name not in table:
        raise PerceptionConfigError(f"{family}: unknown backend {spec!r}; choose one of {', '.join(table)}")
    backend = table[name]
    if arg is not None and backend.arg is None:
        raise PerceptionConfigError(f"{family}: backend {name!r} takes no argument, got {spec!r}")
    return backend, arg


def _noise_presets() -> list[str]:
    try:
        from cgb.perception.oracle.noise import PRESETS
    except ImportError:  # the oracle is optional for configs that do not use it
        return ["none", "paper", "vlm"]
    return list(PRESETS)


def load_backend(family: str, spec: str, table: dict[str, Backend]) -> tuple[type, str | None]:
    """Import the class a spec names (checking its optional packages first) and its argument."""
    backend, arg = _lookup(family, spec, table)
    missing = [pkg for pkg in backend.requires if importlib.util.find_spec(pkg) is None]
    if missing:
        raise PerceptionConfigError(
            f"{family}: backend {_split(spec)[0]!r} needs {', '.join(missing)}: "
            f"pip install -e .[{backend.extra}]"
        )
    module, _, cls = backend.target.partition(":")
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as exc:
        raise PerceptionConfigError(f"{family}: cannot import {module} for {spec!r}: {exc}") from exc
    return getattr(mod, cls), arg


def build_perception(
    cfg: PerceptionConfig | dict[str, Any] | None = None,
    *,
    labels: dict[str, dict[int, str]] | None = None,
    seed: int | None = None,
) -> Perception:
    """The ``Perception`` bundle ``cfg`` describes (default: all oracle, noise preset ``vlm``).

    ``labels`` (scan id -> object id -> category) is required when any
    component is an oracle. ``seed`` overrides ``cfg.seed`` (runners pass a
    per-sample seed). Cheap to call per sample: the HF backends load their
    weights lazily, once per process.
    """
    if cfg is None:
        cfg = PerceptionConfig()
    elif isinstance(cfg, dict):
        cfg = PerceptionConfig.from_dict(cfg)
    cfg.validate()
    seed = cfg.seed if seed is None else int(seed)
    uses_oracle = "oracle" in (_split(cfg.vlm)[0], _split(cfg.detector)[0], _split(cfg.segmenter)[0])
    if uses_oracle and labels is None:
        raise PerceptionConfigError(
            "labels: oracle perception needs the label map (scan id -> object id -> category)"
        )

    vlm_cls, vlm_arg = load_backend("vlm", cfg.vlm, VLMS)
    if _split(cfg.vlm)[0] == "oracle":
        vlm = vlm_cls(labels, noise=cfg.noise, seed=seed, detail=cfg.detail)
    else:
        kwargs: dict[str, Any] = {"base_url": cfg.base_url, "detail": cfg.detail}
        if cfg.cache is not None:
            kwargs["cache"] = None if cfg.cache == "off" else cfg.cache
        vlm = vlm_cls(vlm_arg or DEFAULT_OPENAI_MODEL, **kwargs)

    det_cls, det_arg = load_backend("detector", cfg.detector, DETECTORS)
    if _split(cfg.detector)[0] == "oracle":
        detector = det_cls(labels, noise=cfg.noise, seed=seed)
    else:
        detector = det_cls(det_arg) if det_arg else det_cls()

    seg_cls, seg_arg = load_backend("segmenter", cfg.segmenter, SEGMENTERS)
    if _split(cfg.segmenter)[0] == "oracle":
        segmenter = seg_cls(noise=cfg.noise, seed=seed)
    else:
        segmenter = seg_cls(seg_arg) if seg_arg else seg_cls()
    return Perception(vlm, detector, segmenter)
