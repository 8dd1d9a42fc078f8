"""How test samples are drawn: cgb's default, or the paper's reading of its appendix.

The paper (appendix "Test Samples") draws 250 *validation* instances: for each
sample a reference scan S_c and one rescan of it at random as S_p, a target
and its description, "a fixed number of instances from each relation type"
(ReferIt3D's types: horizontal proximity, vertical proximity, support,
between), the anchor within 1.5 m, target and anchor "static or changed".
The authors' released sampler differs: it filters scenes of type ``train``
and takes the target from the rescan's annotated rigid moves. ``cgb``'s own
default, kept so that earlier benchmarks stay reproducible, uses every scene,
one S_p per scene for all its samples, and an even quota over the seven fine
relations. Every choice is a field, so either reading can be built and named.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, fields
from typing import Literal

from cgb.benchmark.record import COARSE_TYPE, RELATIONS

PROTOCOLS = ("cgb", "paper")
SPLITS = ("all", "train", "validation", "test")
PREVIOUS = ("scene", "sample")
QUOTAS = ("relation", "type")
TARGETS = ("any", "moved")
COARSE_TYPES = ("horizontal", "vertical", "support", "between")
"""ReferIt3D's reference types without allocentric, the paper's "relation types"."""


@dataclass(frozen=True)
class SamplingProtocol:
    """How ``cgb build`` draws its test samples."""

    name: str = "cgb"
    """The preset this started from (``cgb`` or ``paper``); changed fields are listed in ``describe``."""
    split: Literal["all", "train", "validation", "test"] = "all"
    """Scenes whose 3RScan.json ``type`` is this (``all``: every scene). The paper: validation;
    the authors' released sampler: train."""
    previous: Literal["scene", "sample"] = "scene"
    """S_p drawn once per scene for all its samples (``scene``) or per sample (``sample``, the paper)."""
    quota: Literal["relation", "type"] = "relation"
    """The even quota is over the 7 fine relations (``relation``) or the 4 relation types
    (``type``: horizontal, vertical, support, between; the paper)."""
    targets: Literal["any", "moved"] = "any"
    """Targets static or changed as they come (``any``, the paper's text), or only targets the
    annotations say moved between S_p and S_c (``moved``, the authors' released sampler)."""

    def __post_init__(self) -> None:
        for f, allowed in (("name", PROTOCOLS), ("split", SPLITS), ("previous", PREVIOUS), ("quota", QUOTAS),
                           ("targets", TARGETS)):
            if getattr(self, f) not in allowed:
                raise ValueError(f"sampling protocol {f}: expected one of {' | '.join(allowed)}, "
                                 f"got {getattr(self, f)!r}")

    def group(self, relation: str) -> str:
        """The quota group of a fine relation under this protocol."""
        return COARSE_TYPE[relation] if self.quota == "type" else relation

    @property
    def groups(self) -> tuple[str, ...]:
        return COARSE_TYPES if self.quota == "type" else RELATIONS

    def to_dict(self) -> dict[str, str]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def describe(self) -> str:
        """``paper`` or ``paper (targets moved)``: the preset and what differs from it."""
        base = preset(self.name)
        diff = [f"{f.name} {getattr(self, f.name)}" for f in fields(self)
                if f.name != "name" and getattr(self, f.name) != getattr(base, f.name)]
        return self.name + (f" ({', '.join(diff)})" if diff else "")


def preset(name: str, **changes: str | None) -> SamplingProtocol:
    """The ``cgb`` or ``paper`` protocol, with ``changes`` (None values ignored)."""
    if name not in PROTOCOLS:
        raise ValueError(f"unknown protocol {name!r}; expected one of {' | '.join(PROTOCOLS)}")
    base = SamplingProtocol() if name == "cgb" else SamplingProtocol(
        name="paper", split="validation", previous="sample", quota="type", targets="any")
    return dataclasses.replace(base, **{k: v for k, v in changes.items() if v is not None})
