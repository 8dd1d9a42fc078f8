"""Client-side request and token rate limits shared by every worker and thread of a run.

A provider's limits (requests and tokens per minute) hold for the account, not
for one process: ``--workers 8 --concurrency 16`` sends 128 requests at once
and gets a storm of 429s. ``RateLimit(rpm, tpm)`` keeps a run under them with
two token buckets (requests, tokens), each refilled at its rate and holding at
most ``burst_s`` seconds of it (at least one request, and one call's tokens),
so over any window of T seconds at most ``burst + rate * T`` is sent.

Where the buckets live decides who shares them:

- ``path``: a small SQLite file (``RUN/vlm-rate.sqlite``), updated in one
  ``BEGIN IMMEDIATE`` transaction per take, so every process and thread on a
  machine (or on a filesystem every node mounts) draws from the same buckets;
- ``actor``: a named Ray actor (the Ray executor starts one per run), shared by
  every actor of the run on any node;
- neither: buckets in this process only.

A call's tokens are not known before it is made: ``estimate_tokens`` counts
the prompt (4 characters a token, images by OpenAI's tile rule) plus the
answer's allowance, and the caller corrects the bucket with the real usage
afterwards (``adjust``). A call larger than the bucket waits for a full bucket
and leaves it in debt, so the long-run rate still holds. Waiting never passes
the sample's deadline: ``wait_for`` raises ``SampleTimeout`` rather than sleep
past it.
"""

from __future__ import annotations

import logging
import math
import sqlite3
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from cgb import limits

log = logging.getLogger(__name__)
REQUESTS, TOKENS = "requests", "tokens"
#: Tokens an answer is assumed to take before its real usage is known (when max_tokens is unset).
ANSWER_TOKENS = 300
#: Longest sleep between two looks at the buckets, seconds.
POLL_S = 0.25


@dataclass(frozen=True)
class RateLimit:
    """Requests and tokens per minute for a run's VLM calls, and where their buckets live."""

    rpm: float | None = None
    """Requests per minute (None = no limit)."""
    tpm: float | None = None
    """Tokens per minute, prompt + completion (None = no limit)."""
    path: str | None = None
    """SQLite file holding the buckets, shared by every process that opens it."""
    actor: str | None = None
    """Name of the Ray actor holding the buckets (set by the Ray executor)."""
    burst_s: float = 1.0
    """Each bucket holds this many seconds of its rate (at least one request)."""

    def __post_init__(self) -> None:
        for name in ("rpm", "tpm"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"--{name}: must be a positive number, got {v!r}")
        if not self.burst_s > 0:
            raise ValueError(f"RateLimit: burst_s must be > 0, got {self.burst_s!r}")

    @property
    def active(self) -> bool:
        return self.rpm is not None or self.tpm is not None

    def rates(self) -> dict[str, tuple[float, float]]:
        """kind -> (refill per second, capacity)."""
        out = {}
        if self.rpm is not None:
            out[REQUESTS] = (self.rpm / 60.0, max(1.0, self.rpm / 60.0 * self.burst_s))
        if self.tpm is not None:
            out[TOKENS] = (self.tpm / 60.0, max(1.0, self.tpm / 60.0 * self.burst_s))
        return out


Levels = dict[str, tuple[float, float]]
"""kind -> (tokens in the bucket, time.time() of that level)."""


def take(levels: Levels, rates: Mapping[str, tuple[float, float]], costs: Mapping[str, float],
         now: float) -> tuple[Levels, float]:
    """(new levels, 0 if ``costs`` were taken, else seconds to wait before trying again).

    A kind admits when its bucket holds the cost (or is full, for a cost above its
    capacity); then the cost is taken, possibly leaving a debt. Nothing is taken unless
    every kind admits.
    """
    out: Levels = {}
    wait = 0.0
    for kind, (rate, cap) in rates.items():
        level, t = levels.get(kind, (cap, now))
        level = min(cap, level + max(0.0, now - t) * rate)
        out[kind] = (level, now)
        need = min(float(costs.get(kind, 0.0)), cap)
        if level < need:
            wait = max(wait, (need - level) / rate)
    if wait > 0:
        return out, wait
    return {k: (lv - float(costs.get(k, 0.0)), now) for k, (lv, _) in out.items()}, 0.0


class Bucket(Protocol):
    def take(self, costs: Mapping[str, float]) -> float:
        """0 when taken, else seconds to wait before trying again."""

    def adjust(self, kind: str, amount: float) -> None:
        """Give ``amount`` back to bucket ``kind`` (negative: take more), within its capacity."""


class MemoryBucket:
    """Buckets shared by the threads of this process."""

    def __init__(self, limit: RateLimit) -> None:
        self.rates = limit.rates()
        self._levels: Levels = {}
        self._lock = threading.Lock()

    def take(self, costs: Mapping[str, float]) -> float:
        with self._lock:
            self._levels, wait = take(self._levels, self.rates, costs, time.time())
            return wait

    def adjust(self, kind: str, amount: float) -> None:
        with self._lock:
            if kind in self._levels and kind in self.rates:
                level, t = self._levels[kind]
                self._levels[kind] = (min(self.rates[kind][1], level + amount), t)


_SCHEMA = "CREATE TABLE IF NOT EXISTS buckets (kind TEXT PRIMARY KEY, level REAL NOT NULL, t REAL NOT NULL)"


class SQLiteBucket:
    """Buckets in one SQLite file, shared by every process and thread that opens it."""

    def __init__(self, limit: RateLimit, path: str | Path, *, timeout: float = 30.0) -> None:
        self.rates = limit.rates()
        self.path = Path(path)
        self.timeout = timeout
        self._warned = False
        self.path.parent.mkdir(parents=True, exist_ok=True)
        con = self._connect()
        try:
            with con:
                con.execute(_SCHEMA)
        finally:
            con.close()

    def _connect(self) -> sqlite3.Connection:
        con = sqlite3.connect(self.path, timeout=self.timeout, isolation_level=None)
        con.execute(f"PRAGMA busy_timeout={int(self.timeout * 1000)}")
        return con

    def _transact(self, step: Any) -> Any:
        con = self._connect()
        try:
            con.execute("BEGIN IMMEDIATE")  # one writer at a time: the read-modify-write is atomic
            try:
                levels = {k: (lv, t) for k, lv, t in con.execute("SELECT kind, level, t FROM buckets")}
                new, result = step(levels)
                con.executemany("INSERT OR REPLACE INTO buckets VALUES (?, ?, ?)",
                                [(k, lv, t) for k, (lv, t) in new.items()])
                con.execute("COMMIT")
            except BaseException:
                con.execute("ROLLBACK")
                raise
            return result
        finally:
            con.close()

    # A bucket file that breaks mid-run (locked past the busy timeout, disk full) must not fail
    # samples: warn once and let requests through (the server's 429s are still retried).
    def _broken(self, exc: Exception) -> None:
        if not self._warned:
            self._warned = True
            log.warning("VLM rate limit %s unusable (%s); requests go on without it", self.path, exc)

    def take(self, costs: Mapping[str, float]) -> float:
        try:
            return self._transact(lambda levels: take(levels, self.rates, costs, time.time()))
        except sqlite3.Error as exc:
            self._broken(exc)
            return 0.0

    def adjust(self, kind: str, amount: float) -> None:
        def step(levels: Levels) -> tuple[Levels, None]:
            if kind not in levels or kind not in self.rates:
                return {}, None
            level, t = levels[kind]
            return {kind: (min(self.rates[kind][1], level + amount), t)}, None

        try:
            self._transact(step)
        except sqlite3.Error as exc:
            self._broken(exc)


class RayBucket:
    """Buckets held by a named Ray actor (``BucketActor``), shared across the cluster."""

    def __init__(self, name: str) -> None:
        import ray

        self._ray = ray
        self._actor = ray.get_actor(name)

    def take(self, costs: Mapping[str, float]) -> float:
        return float(self._ray.get(self._actor.take.remote(dict(costs))))

    def adjust(self, kind: str, amount: float) -> None:
        self._actor.adjust.remote(kind, float(amount))


class BucketActor:
    """The body of the Ray actor behind ``RayBucket`` (wrap with ``ray.remote``)."""

    def __init__(self, limit: RateLimit) -> None:
        self._bucket = MemoryBucket(limit)

    def take(self, costs: dict[str, float]) -> float:
        return self._bucket.take(costs)

    def adjust(self, kind: str, amount: float) -> None:
        self._bucket.adjust(kind, amount)


_OPEN: dict[RateLimit, Bucket] = {}
_OPEN_LOCK = threading.Lock()


def open_bucket(limit: RateLimit | None) -> Bucket | None:
    """The buckets ``limit`` names, opened once per process (None when it limits nothing)."""
    if limit is None or not limit.active:
        return None
    with _OPEN_LOCK:
        bucket = _OPEN.get(limit)
        if bucket is None:
            if limit.actor:
                bucket = RayBucket(limit.actor)
            elif limit.path:
                bucket = SQLiteBucket(limit, limit.path)
            else:
                bucket = MemoryBucket(limit)
            _OPEN[limit] = bucket
        return bucket


def wait_for(bucket: Bucket, costs: Mapping[str, float], where: str = "") -> float:
    """Take ``costs`` from ``bucket``, sleeping while it is empty; seconds waited.

    Raises ``SampleTimeout`` when the wait would pass the sample's deadline.
    """
    waited = 0.0
    while True:
        wait = bucket.take(costs)
        if wait <= 0:
            return waited
        left = limits.remaining()
        if left is not None and left <= wait:
            budget = limits.current().budget
            raise limits.SampleTimeout(
                f"sample exceeded its time budget of {budget:g} s (waiting {wait:.1f} s for the rate limit"
                + (f" before {where})" if where else ")"))
        # Poll at least every POLL_S: calls in flight give back what their estimates overtook.
        nap = min(wait, POLL_S)
        time.sleep(nap)
        waited += nap


def image_tokens(width: int, height: int, detail: str) -> int:
    """Input tokens of one image (OpenAI's rule: 85 at low detail; else 85 + 170 per 512 px tile
    after fitting the image in 2048 x 2048 and its shorter side in 768)."""
    if detail == "low":
        return 85
    w, h = float(width), float(height)
    s = min(1.0, 2048.0 / max(w, h))
    w, h = w * s, h * s
    s = min(1.0, 768.0 / min(w, h))
    w, h = w * s, h * s
    return 85 + 170 * math.ceil(w / 512) * math.ceil(h / 512)


def estimate_tokens(texts: list[str], sizes: list[tuple[int, int]], detail: str,
                    max_tokens: int | None = None) -> int:
    """Tokens a call will use before it is made: text (4 characters a token), images, answer."""
    text = sum(len(t) for t in texts) // 4 + 1
    return text + sum(image_tokens(w, h, detail) for w, h in sizes) + (max_tokens or ANSWER_TOKENS)
