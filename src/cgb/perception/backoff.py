"""Retry delays: full-jitter exponential backoff that honours the server's ``Retry-After``.

After a 429 storm every thread of every worker retries at once if they all wait
the same time; "full jitter" (AWS Architecture Blog, "Exponential Backoff And
Jitter") draws each delay uniformly from ``[0, min(cap, base * 2**attempt)]``,
which spreads them out. When the server says how long to wait (``retry-after-ms``
in milliseconds, as OpenAI sends it, or ``Retry-After`` in seconds or as an HTTP
date) the delay is that wait plus the jitter, so clients that were told the same
wait still do not come back in lockstep. Every delay is capped at ``cap``; the
caller keeps it within the sample's time budget.

``Backoff(seed=...)`` makes the draws reproducible (tests); without a seed each
instance draws from its own OS-seeded generator, so processes and threads differ.
"""

from __future__ import annotations

import email.utils
import random
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any


def retry_after(headers: Mapping[str, str] | Any, now: float | None = None) -> float | None:
    """Seconds the server asked to wait, from ``retry-after-ms`` or ``Retry-After``; None if neither.

    ``Retry-After`` is a number of seconds or an HTTP date (RFC 9110); a date in the past
    is 0. Unreadable values are ignored.
    """
    if headers is None:
        return None
    get = getattr(headers, "get", None)
    if get is None:
        return None
    ms = get("retry-after-ms")
    if ms is not None:
        try:
            return max(0.0, float(ms) / 1000.0)
        except (TypeError, ValueError):
            pass
    value = get("retry-after")
    if value is None:
        return None
    try:
        return max(0.0, float(value))
    except (TypeError, ValueError):
        pass
    try:
        when = email.utils.parsedate_to_datetime(str(value))
    except (TypeError, ValueError, IndexError):
        return None
    if when is None:
        return None
    return max(0.0, when.timestamp() - (time.time() if now is None else now))


@dataclass
class Backoff:
    """Full-jitter exponential delays (seconds), optionally after a server-given wait."""

    base: float = 1.0
    """Upper end of the first retry's jitter, seconds; doubled each attempt (0 = no waiting)."""
    cap: float = 60.0
    """No delay is longer than this, seconds."""
    seed: int | None = None
    """Seed of the jitter (None = a generator of its own, seeded by the OS)."""
    _rng: random.Random = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._rng = random.Random(self.seed)

    def delay(self, attempt: int, server_wait: float | None = None) -> float:
        """Seconds before retry number ``attempt + 1`` (``attempt`` = 0 after the first failure)."""
        jitter = self._rng.uniform(0.0, min(self.cap, self.base * 2.0 ** attempt)) if self.base > 0 else 0.0
        return min(self.cap, (server_wait or 0.0) + jitter)
