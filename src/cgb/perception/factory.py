"""Build a ``Perception`` bundle from a ``PerceptionConfig`` (``cgb.perception.config``).

Each family (VLM, detector, segmenter) has a small table mapping a backend
name to a lazily imported class and the optional packages it needs
(``config.VLMS`` ...). A spec is ``name`` or ``name:ARG`` (split at the first
colon): the model for ``openai:MODEL``, a local path or hub id for
``gdino:PATH`` / ``sam:PATH``. An unknown name or a missing optional
dependency is an error with the list of names or the ``pip install`` line to
run, never a silent fallback.

Oracle components perceive from the frames' instance layer and need the label
map ``labels[scan_id][object_id] -> category``; the noise preset and seed apply
to them only.
"""

from __future__ import annotations

import importlib.util
from typing import Any

from cgb.loading import LoadError, load_object
from cgb.perception.base import Perception
from cgb.perception.config import (  # noqa: F401 (re-exported: the factory's names)
    DEFAULT_OPENAI_MODEL,
    DETAILS,
    DETECTORS,
    SEGMENTERS,
    VLMS,
    Backend,
    PerceptionConfig,
    PerceptionConfigError,
    lookup,
    perception_config,
    split_spec,
)


def load_backend(family: str, spec: str, table: dict[str, Backend]) -> tuple[type, str | None]:
    """Import the class a spec names (checking its optional packages first) and its argument."""
    backend, arg = lookup(family, spec, table)
    missing = [pkg for pkg in backend.requires if importlib.util.find_spec(pkg) is None]
    if missing:
        raise PerceptionConfigError(
            f"{family}: backend {split_spec(spec)[0]!r} needs {', '.join(missing)}: "
            f"pip install -e .[{backend.extra}]"
        )
    try:
        return load_object(backend.target), arg
    except LoadError as exc:
        raise PerceptionConfigError(f"{family}: {exc} for {spec!r}") from exc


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
    weights lazily, once per process. The bundle's ``name`` is ``cfg.name``.
    """
    if cfg is None:
        cfg = PerceptionConfig()
    elif isinstance(cfg, dict):
        cfg = PerceptionConfig.from_dict(cfg)
    cfg.validate()
    seed = cfg.seed if seed is None else int(seed)
    if cfg.uses_oracle and labels is None:
        raise PerceptionConfigError(
            "labels: oracle perception needs the label map (scan id -> object id -> category)"
        )

    vlm_cls, vlm_arg = load_backend("vlm", cfg.vlm, VLMS)
    if split_spec(cfg.vlm)[0] == "oracle":
        vlm = vlm_cls(labels, noise=cfg.noise, seed=seed, detail=cfg.detail)
    else:
        kwargs: dict[str, Any] = {"base_url": cfg.base_url, "detail": cfg.detail}
        if cfg.cache is not None:
            kwargs["cache"] = None if cfg.cache == "off" else cfg.cache
        vlm = vlm_cls(vlm_arg or VLMS[split_spec(cfg.vlm)[0]].default, **kwargs)

    det_cls, det_arg = load_backend("detector", cfg.detector, DETECTORS)
    if split_spec(cfg.detector)[0] == "oracle":
        detector = det_cls(labels, noise=cfg.noise, seed=seed)
    else:
        detector = det_cls(det_arg) if det_arg else det_cls()

    seg_cls, seg_arg = load_backend("segmenter", cfg.segmenter, SEGMENTERS)
    if split_spec(cfg.segmenter)[0] == "oracle":
        segmenter = seg_cls(noise=cfg.noise, seed=seed)
    else:
        segmenter = seg_cls(seg_arg) if seg_arg else seg_cls()
    return Perception(vlm, detector, segmenter)
