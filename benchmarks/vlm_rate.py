"""429 storms with and without a client-side ``--rpm``: many threads against a rate-limited server.

Run: .venv/bin/python benchmarks/vlm_rate.py [--threads 16] [--asks 8] [--limit 20] [--rpm 1100]

A local chat-completions server (``tests/perception/fake_openai.py``) enforces a
provider's limit of ``--limit`` requests per second (a bucket of one second's
worth; past it, HTTP 429 with ``Retry-After: 1``). ``--threads`` episodes ask
``--asks`` questions each through one ``OpenAIVLM`` each, with the default
retry policy (4 retries, full-jitter backoff from 1 s). Printed for each run,
without a client-side limit and with ``--rpm``: requests sent, 429s received,
calls that failed after their retries, and wall seconds.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import threading
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "src")]

from tests.perception.fake_openai import FakeOpenAIServer, error_body  # noqa: E402
from tests.perception.question_samples import example  # noqa: E402

from cgb import limits  # noqa: E402
from cgb.perception import ratelimit  # noqa: E402
from cgb.perception.openai_vlm import OpenAIVLM  # noqa: E402
from cgb.perception.questions import VLMError  # noqa: E402


class Provider:
    """A server-side limit of ``rate`` requests a second (bucket of one second's worth)."""

    def __init__(self, rate: float) -> None:
        self.rate, self.level, self.t = rate, rate, time.monotonic()
        self.limited = 0
        self.lock = threading.Lock()

    def __call__(self, body):
        with self.lock:
            now = time.monotonic()
            self.level = min(self.rate, self.level + (now - self.t) * self.rate)
            self.t = now
            if self.level < 1:
                self.limited += 1
                return (*error_body(429, "rate limited"), {"Retry-After": "1"})
            self.level -= 1
        return '{"verifiable": true}'


def trial(threads: int, asks: int, rate: float, rpm: float | None) -> dict:
    provider = Provider(rate)
    failed = 0
    lock = threading.Lock()
    with tempfile.TemporaryDirectory() as tmp, FakeOpenAIServer(provider) as server:
        bucket = ratelimit.open_bucket(ratelimit.RateLimit(rpm=rpm, path=f"{tmp}/rate.sqlite")) if rpm else None

        def episode(k: int) -> None:
            nonlocal failed
            vlm = OpenAIVLM(base_url=server.base_url, cache=None)
            with limits.limited(rate=bucket):
                for i in range(asks):
                    try:
                        vlm.ask(replace(example("query_classification"), repeat=k * 1000 + i))
                    except VLMError:
                        with lock:
                            failed += 1

        t0 = time.perf_counter()
        ts = [threading.Thread(target=episode, args=(k,)) for k in range(threads)]
        for t in ts:
            t.start()
        for t in ts:
            t.join()
        seconds = time.perf_counter() - t0
        sent = len(server.requests)
    return {"rpm": rpm, "sent": sent, "429": provider.limited, "failed": failed, "seconds": round(seconds, 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=16)
    ap.add_argument("--asks", type=int, default=8)
    ap.add_argument("--limit", type=float, default=20.0, help="the server's requests per second")
    ap.add_argument("--rpm", type=float, default=1100.0, help="the client-side limit of the second run")
    args = ap.parse_args()
    os.environ.setdefault("OPENAI_API_KEY", "sk-benchmark")
    print(f"{args.threads} threads x {args.asks} asks, server limit {args.limit:g}/s")
    for rpm in (None, args.rpm):
        r = trial(args.threads, args.asks, args.limit, rpm)
        print(f"  --rpm {r['rpm'] or 'none':>6}: {r['sent']:4d} requests, {r['429']:4d} x 429, "
              f"{r['failed']:3d} calls failed, {r['seconds']:6.1f} s")


if __name__ == "__main__":
    main()
