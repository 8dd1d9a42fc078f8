"""The method protocol: ``Method.run(env) -> Prediction``, with a trace of what it did.

A method gets a ``GroundingEnv`` (query, free memory frames, start pose,
``observe``) and a ``Perception`` bundle at construction. It never sees the
scan, its objects or the target; the evaluator scores its ``Prediction`` and
reads its ``Trace`` for module diagnostics.
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

from cgb.geometry import Box3D
from cgb.perception.questions import NO_USAGE, Usage

if TYPE_CHECKING:
    from collections.abc import Iterator

    from cgb.env.environment import GroundingEnv


def frame_key(frame: Any) -> str:
    """``"<scan_id>/<frame_id>"``: names a memory frame (scan S_p, memory index) or an
    observation (scan S_c, index in the episode's observations) in trace events, so the
    evaluator can look the frame up again for module diagnostics."""
    return f"{frame.scan_id}/{frame.frame_id}"


@dataclass
class Trace:
    """What a method did in one episode, for reports and module diagnostics.

    ``events`` are JSON-serialisable dicts in order, each with at least
    ``module`` (e.g. "query_analysis", "memory_retrieval", "projection") and
    whatever that module decided (chosen frame ids, answers, 2D boxes ...).
    """

    events: list[dict[str, Any]] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    """Wall seconds per module, summed."""
    usage: Usage = NO_USAGE
    """VLM calls, tokens and USD of the answers counted (``add_usage``)."""

    def log(self, module: str, **data: Any) -> None:
        self.events.append({"module": module, **data})

    @contextmanager
    def timed(self, module: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.timings[module] = self.timings.get(module, 0.0) + time.perf_counter() - t0

    def add_usage(self, answer: Any) -> None:
        """Count a perception ``Answer``'s usage (calls, tokens, USD; one call when it carries none)."""
        self.usage = self.usage + Usage.of(answer)

    @property
    def vlm_calls(self) -> int:
        return self.usage.calls

    @property
    def prompt_tokens(self) -> int:
        return self.usage.prompt_tokens

    @property
    def completion_tokens(self) -> int:
        return self.usage.completion_tokens

    @property
    def cost_usd(self) -> float:
        return self.usage.cost_usd

    def to_dict(self) -> dict[str, Any]:
        return {
            "events": self.events,
            "timings": self.timings,
            "vlm_calls": self.vlm_calls,
            "prompt_tokens": self.prompt_tokens,
            "completion_tokens": self.completion_tokens,
            "cost_usd": self.cost_usd,
        }


@dataclass
class Prediction:
    """A method's answer for one sample: a box (or none) and its trace."""

    box: Box3D | None
    """Predicted axis-aligned box in the standardized frame; None = no answer (IoU 0)."""
    trace: Trace = field(default_factory=Trace)


@runtime_checkable
class Method(Protocol):
    """A grounding method. Construct with its config and a ``Perception``; run per sample."""

    name: str
    """Short name recorded with results (e.g. ``mcg``, ``wg``)."""

    def run(self, env: GroundingEnv) -> Prediction: ...
