"""Wall-clock limits of one episode: the per-request timeout and the sample's deadline.

The runner sets them around each episode (``limited(...)``); they live in a
context variable, so every thread running an episode has its own. Backends and
the renderer read them: ``check(where)`` raises ``SampleTimeout`` once the
sample's deadline has passed, and ``request_timeout(default)`` gives the seconds
one HTTP request may take (the run's ``--request-timeout`` when set, else the
backend's own, never more than what is left of the sample's budget). ``rate``
carries the run's shared request/token buckets (``cgb.perception.ratelimit``)
to the backends of every episode.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass
from typing import Any

__all__ = ["Limits", "SampleTimeout", "check", "current", "limited", "remaining", "request_timeout"]


class SampleTimeout(TimeoutError):
    """The sample ran past its wall-clock budget (``--sample-timeout``)."""


@dataclass(frozen=True)
class Limits:
    """Limits in force for the episode running on this thread."""

    request_timeout: float | None = None
    """Seconds one VLM request may take; None = the backend's own timeout."""
    deadline: float | None = None
    """``time.monotonic()`` by which the sample must be finished; None = no budget."""
    budget: float | None = None
    """The sample's budget in seconds (for messages)."""
    rate: Any = None
    """The run's rate-limit buckets (``cgb.perception.ratelimit.Bucket``); None = no client-side limit."""


_NO_LIMITS = Limits()
_LIMITS: ContextVar[Limits] = ContextVar("cgb_limits", default=_NO_LIMITS)


def current() -> Limits:
    return _LIMITS.get()


@contextmanager
def limited(*, request_timeout: float | None = None, sample_timeout: float | None = None,
            rate: Any = None) -> Iterator[Limits]:
    """Run the block under these limits (``sample_timeout`` seconds from now)."""
    deadline = None if sample_timeout is None else time.monotonic() + float(sample_timeout)
    token = _LIMITS.set(Limits(request_timeout, deadline, sample_timeout, rate))
    try:
        yield _LIMITS.get()
    finally:
        _LIMITS.reset(token)


def remaining() -> float | None:
    """Seconds left of the sample's budget (None without one; may be negative)."""
    d = _LIMITS.get().deadline
    return None if d is None else d - time.monotonic()


def check(where: str = "") -> None:
    """Raise ``SampleTimeout`` when the sample's deadline has passed."""
    lim = _LIMITS.get()
    if lim.deadline is not None and time.monotonic() >= lim.deadline:
        at = f" ({where})" if where else ""
        raise SampleTimeout(f"sample exceeded its time budget of {lim.budget:g} s{at}")


def request_timeout(default: float) -> float:
    """Seconds the next request may take: the run's override or ``default``, within the budget left."""
    lim = _LIMITS.get()
    t = float(lim.request_timeout if lim.request_timeout is not None else default)
    left = remaining()
    if left is not None:
        t = min(t, max(left, 0.001))
    return t
