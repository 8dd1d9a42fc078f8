"""Which perception a run uses, and the one way to spell it: ``PerceptionConfig`` and its name.

The same string means the same perception in the CLI (``--perception``, and
``--vlm`` / ``--detector`` / ``--segmenter`` for one part each), the Python API
(``perception="..."``), a run's ``config.json`` (``perception_name``) and every
result row (``perception``, the name the built backends give)::

    PERCEPTION := PART                          the VLM; detector and segmenter are oracles
                | ROLE=PART[,ROLE=PART]...      ROLE: vlm, det, seg (a role not given is an oracle)
    PART       := oracle[/NOISE][/DETAIL]       NOISE: none | paper | vlm; DETAIL (the VLM only): low | high
                | openai[:MODEL][/DETAIL]       MODEL may hold '/' and ':'; a last /low or /high is the detail
                | gdino[:MODEL] | sam[:MODEL]   a local folder or a hub id (detector, segmenter)

Every oracle component shares one noise preset: ``vlm`` wherever an oracle is
used unless a part names another (two parts naming different presets are an
error); no preset applies when none is an oracle. The image detail defaults to
``high``. So ``oracle`` is ``oracle/vlm``, ``openai:gpt-4.1-2025-04-14`` is
``vlm=openai:gpt-4.1-2025-04-14/high,det=oracle/vlm,seg=oracle/vlm`` (the
canonical spelling, ``PerceptionConfig.name``, is the form results record), and
``openai:Qwen/Qwen2.5-VL-7B-Instruct`` names that model. The server
(``base_url``) and the response cache are no part of a perception's name: they
do not change what it answers.

Each family (VLM, detector, segmenter) has a small table mapping a backend name
to a lazily imported class (``cgb.perception.factory`` builds them) and the
optional packages it needs.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

from cgb.perception.oracle.noise import PRESETS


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
    default: str | None = None
    """The argument when none is given (the model a bare ``openai`` / ``gdino`` / ``sam`` means)."""


DEFAULT_OPENAI_MODEL = "gpt-4.1-2025-04-14"
_HF = ("torch", "transformers")
VLMS: dict[str, Backend] = {
    "oracle": Backend("cgb.perception.oracle:OracleVLM"),
    "openai": Backend("cgb.perception.openai_vlm:OpenAIVLM", ("openai",), "openai", "model", DEFAULT_OPENAI_MODEL),
}
DETECTORS: dict[str, Backend] = {
    "oracle": Backend("cgb.perception.oracle:OracleDetector"),
    "gdino": Backend("cgb.perception.hf_models:GroundingDinoDetector", _HF, "hf", "model path or hub id",
                     "IDEA-Research/grounding-dino-tiny"),
}
SEGMENTERS: dict[str, Backend] = {
    "oracle": Backend("cgb.perception.oracle:OracleSegmenter"),
    "sam": Backend("cgb.perception.hf_models:SamSegmenter", _HF, "hf", "model path or hub id", "facebook/sam-vit-base"),
}
DETAILS = ("low", "high")
NOISE_PRESETS = tuple(PRESETS)
"""The oracle's noise presets (``none``, ``paper``, ``vlm``)."""
ROLES = {"vlm": ("vlm", VLMS), "det": ("detector", DETECTORS), "seg": ("segmenter", SEGMENTERS)}
"""A role's short name in a spelling -> (``PerceptionConfig`` field, its table)."""


def split_spec(spec: str) -> tuple[str, str | None]:
    """``name:ARG`` -> (lower-case name, ARG or None), split at the first colon (a model keeps its own)."""
    name, sep, arg = str(spec).partition(":")
    return name.strip().lower(), (arg.strip() or None) if sep else None


def lookup(family: str, spec: str, table: dict[str, Backend]) -> tuple[Backend, str | None]:
    """The table entry and argument a backend spec names; ``PerceptionConfigError`` naming the family."""
    name, arg = split_spec(spec)
    if name not in table:
        raise PerceptionConfigError(f"{family}: unknown backend {spec!r}; choose one of {', '.join(table)}")
    backend = table[name]
    if arg is not None and backend.arg is None:
        raise PerceptionConfigError(f"{family}: backend {name!r} takes no argument, got {spec!r}")
    return backend, arg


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
            object.__setattr__(self, "noise", "vlm" if self.uses_oracle else "none")

    @property
    def uses_oracle(self) -> bool:
        return "oracle" in (split_spec(self.vlm)[0], split_spec(self.detector)[0], split_spec(self.segmenter)[0])

    def validate(self) -> PerceptionConfig:
        """Raise ``PerceptionConfigError`` naming the bad field; returns self for chaining."""
        for field, table in ROLES.values():
            lookup(field, getattr(self, field), table)
        if self.detail not in DETAILS:
            raise PerceptionConfigError(f"detail: must be one of {', '.join(DETAILS)}, got {self.detail!r}")
        if self.noise not in NOISE_PRESETS:
            raise PerceptionConfigError(f"noise: unknown preset {self.noise!r}; choose one of {', '.join(NOISE_PRESETS)}")
        if self.noise != "none" and not self.uses_oracle:
            raise PerceptionConfigError(
                f"noise: preset {self.noise!r} applies to oracle components only, and none is selected"
            )
        if self.base_url is not None and split_spec(self.vlm)[0] != "openai":
            raise PerceptionConfigError(f"base_url: only used with --vlm openai[:MODEL], not {self.vlm!r}")
        if self.cache is not None and not str(self.cache).strip():
            raise PerceptionConfigError("cache: empty path (use 'off' to disable the cache)")
        if not isinstance(self.seed, int):
            raise PerceptionConfigError(f"seed: must be an integer, got {self.seed!r}")
        return self

    @property
    def name(self) -> str:
        """The canonical spelling: what the built backends are named, as every result row records it."""
        parts = {role: part_name(role, getattr(self, field), self) for role, (field, _) in ROLES.items()}
        if len(set(parts.values())) == 1:
            return parts["vlm"]
        return ",".join(f"{role}={p}" for role, p in parts.items())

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


def part_name(role: str, spec: str, cfg: PerceptionConfig) -> str:
    """The name of one component, as its backend calls itself (``oracle/vlm``, ``openai:MODEL/high``, ...)."""
    field, table = ROLES[role]
    name, arg = split_spec(spec)
    if name == "oracle":
        return f"oracle/{cfg.noise}" + ("/low" if role == "vlm" and cfg.detail == "low" else "")
    arg = arg or table[name].default
    if role == "vlm":
        return f"{name}:{arg}/{cfg.detail}"
    return f"{name}:{arg}"


@dataclass(frozen=True)
class _Part:
    spec: str
    """The backend spec (``oracle``, ``openai:MODEL``, ``gdino:PATH``)."""
    noise: str | None = None
    detail: str | None = None


def parse_part(role: str, text: str) -> _Part:
    """One ``PART`` of a spelling for ``role`` (``vlm``, ``det``, ``seg``)."""
    field, table = ROLES[role]
    text = str(text).strip()
    name, arg = split_spec(text)
    if name.startswith("oracle"):  # oracle[/NOISE][/DETAIL]
        head, *rest = text.split("/")
        if head.strip().lower() != "oracle" or len(rest) > 2:
            raise PerceptionConfigError(f"{field}: {text!r} is not oracle[/NOISE][/DETAIL]")
        noise = rest[0].strip().lower() if rest else None
        detail = rest[1].strip().lower() if len(rest) > 1 else None
        if noise is not None and noise not in NOISE_PRESETS:
            raise PerceptionConfigError(f"{field}: unknown noise preset {noise!r} in {text!r}; choose one of "
                                        f"{', '.join(NOISE_PRESETS)}")
        if detail is not None and role != "vlm":
            raise PerceptionConfigError(f"{field}: {text!r}: an image detail goes with the VLM only")
        if detail is not None and detail not in DETAILS:
            raise PerceptionConfigError(f"{field}: {text!r}: the detail must be one of {', '.join(DETAILS)}")
        return _Part("oracle", noise, detail)
    detail = None
    if role == "vlm" and arg is None and "/" in name:  # openai/low
        name, _, last = name.partition("/")
        if last not in DETAILS:
            raise PerceptionConfigError(f"{field}: {text!r}: expected NAME[:MODEL][/{'|'.join(DETAILS)}]")
        detail = last
    elif role == "vlm" and arg is not None:  # openai:MODEL[/DETAIL], MODEL may hold '/' and ':'
        model, slash, last = arg.rpartition("/")
        if slash and last.strip().lower() in DETAILS:
            arg, detail = model.strip() or None, last.strip().lower()
    spec = name if arg is None else f"{name}:{arg}"
    lookup(field, spec, table)
    return _Part(spec, None, detail)


def perception_config(spelling: str | None = None, *, vlm: str | None = None, detector: str | None = None,
                      segmenter: str | None = None, noise: str | None = None, detail: str | None = None,
                      base_url: str | None = None, cache: str | None = None, seed: int = 0) -> PerceptionConfig:
    """A validated ``PerceptionConfig`` from a spelling and/or one part per role (the CLI's flags).

    A role given twice (in ``spelling`` and as its own argument), or a noise or detail given in a
    part and as an argument with another value, is a ``PerceptionConfigError`` naming it.
    """
    parts: dict[str, _Part] = {}
    if spelling is not None:
        try:
            parts = parse_spelling(spelling)
            _agreed("noise", {p.noise for p in parts.values()})
            _agreed("detail", {p.detail for p in parts.values()})
        except PerceptionConfigError as e:
            raise PerceptionConfigError(f"perception {spelling!r}: {e}") from None
    for role, text in (("vlm", vlm), ("det", detector), ("seg", segmenter)):
        if text is None:
            continue
        if role in parts and spelling is not None:
            raise PerceptionConfigError(f"{ROLES[role][0]}: given twice (also in the perception {spelling!r})")
        parts[role] = parse_part(role, text)
    noises = {p.noise for p in parts.values()} | {None if noise is None else str(noise).strip().lower()}
    details = {p.detail for p in parts.values()} | {detail}
    cfg = PerceptionConfig(
        vlm=parts["vlm"].spec if "vlm" in parts else "oracle",
        detector=parts["det"].spec if "det" in parts else "oracle",
        segmenter=parts["seg"].spec if "seg" in parts else "oracle",
        noise=_agreed("noise", noises), detail=_agreed("detail", details) or "high", base_url=base_url, cache=cache,
        seed=seed,
    )
    return cfg.validate()


def _agreed(what: str, values: set[str | None]) -> str | None:
    """The one value given (None for none); ``PerceptionConfigError`` when two differ."""
    given = sorted(v for v in values if v is not None)
    if len(given) > 1:
        if what == "noise":
            raise PerceptionConfigError(f"noise: one preset for every oracle component, got {', '.join(given)}")
        raise PerceptionConfigError(f"{what}: given as {' and '.join(given)}")
    return given[0] if given else None


def parse_spelling(text: str) -> dict[str, _Part]:
    """The parts of a ``PERCEPTION`` by role (a single ``PART`` is the VLM's)."""
    text = str(text).strip()
    if not text:
        raise PerceptionConfigError("empty (write e.g. oracle, oracle/paper or openai:MODEL)")
    if "=" not in text:
        return {"vlm": parse_part("vlm", text)}
    parts: dict[str, _Part] = {}
    for item in text.split(","):
        role, sep, part = item.partition("=")
        role = role.strip().lower()
        if not sep or role not in ROLES:
            raise PerceptionConfigError(f"{item.strip()!r} is not ROLE=PART (roles {', '.join(ROLES)})")
        if role in parts:
            raise PerceptionConfigError(f"role {role} given twice")
        parts[role] = parse_part(role, part)
    return parts
