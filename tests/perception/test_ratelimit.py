"""Client-side --rpm / --tpm: token buckets shared by threads and processes never let a burst through."""

from __future__ import annotations

import multiprocessing as mp
import threading
from dataclasses import replace
from pathlib import Path

import pytest

from cgb import limits
from cgb.perception import ratelimit
from cgb.perception.openai_vlm import OpenAIVLM
from cgb.perception.ratelimit import RateLimit, SQLiteBucket, estimate_tokens, image_tokens, take
from tests.perception.fake_openai import FakeOpenAIServer, scripted
from tests.perception.question_samples import example

OK = '{"verifiable": true}'


@pytest.fixture(autouse=True)
def _key(monkeypatch) -> None:
    monkeypatch.setenv("OPENAI_API_KEY", "sk-test-RATE-0123456789")


def within_bucket(times: list[float], rate: float, burst: float, slack: float = 1.0) -> bool:
    """Every window [t_i, t_j] of the sorted send times holds at most burst + rate * (t_j - t_i) sends
    (+ ``slack`` for requests that arrive in another order than they were let through)."""
    t = sorted(times)
    return all(j - i + 1 <= burst + rate * (t[j] - t[i]) + slack
               for i in range(len(t)) for j in range(i + 1, len(t)))


def test_take_refills_admits_and_runs_into_debt() -> None:
    rates = {"requests": (2.0, 3.0)}  # 2 per second, 3 in the bucket
    levels, now, admitted = {}, 100.0, []
    for _ in range(40):  # a greedy caller polling every 0.05 s
        levels, wait = take(levels, rates, {"requests": 1}, now)
        if wait == 0:
            admitted.append(now)
        now += 0.05
    assert admitted[:3] == [100.0, 100.05, 100.1]  # the burst
    assert within_bucket(admitted, 2.0, 3.0, slack=0) and len(admitted) == 3 + 3  # + 2/s for ~1.95 s
    # A cost above the capacity waits for a full bucket, then leaves a debt that the rate repays.
    levels, wait = take({}, {"tokens": (10.0, 50.0)}, {"tokens": 200}, 0.0)
    assert wait == 0 and levels["tokens"][0] == -150
    _, wait = take(levels, {"tokens": (10.0, 50.0)}, {"tokens": 200}, 1.0)
    assert wait == pytest.approx((50 - (-150 + 10)) / 10.0)
    # Nothing is taken unless every bucket admits.
    both = {"requests": (1.0, 1.0), "tokens": (1.0, 5.0)}
    levels, wait = take({}, both, {"requests": 1, "tokens": 9}, 0.0)
    assert wait == 0
    levels2, wait = take(levels, both, {"requests": 1, "tokens": 1}, 0.5)
    assert wait > 0 and levels2["requests"][0] == pytest.approx(0.5)


def test_rate_limit_settings() -> None:
    assert RateLimit(rpm=120).rates() == {"requests": (2.0, 2.0)}
    assert RateLimit(rpm=30).rates()["requests"] == (0.5, 1.0)  # at least one request fits
    assert RateLimit(tpm=60000, burst_s=2).rates() == {"tokens": (1000.0, 2000.0)}
    assert not RateLimit().active and RateLimit(tpm=1).active
    for bad in (0, -5, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="--rpm"):
            RateLimit(rpm=bad)


def test_token_estimates() -> None:
    assert image_tokens(1024, 1024, "high") == 765  # OpenAI's worked examples
    assert image_tokens(2048, 4096, "high") == 1105
    assert image_tokens(4096, 8192, "low") == 85
    assert estimate_tokens(["x" * 400], [(1024, 1024)], "high", max_tokens=50) == 101 + 765 + 50
    assert estimate_tokens(["abc"], [], "low") == 1 + ratelimit.ANSWER_TOKENS


class Recording:
    """A bucket that notes the time.time() of every take it admits (the bucket's own view)."""

    def __init__(self, inner) -> None:
        self.inner, self.times, self._lock = inner, [], threading.Lock()

    def take(self, costs):
        wait = self.inner.take(costs)
        if wait == 0:
            with self._lock:
                self.times.append(__import__("time").time())
        return wait

    def adjust(self, kind, amount):
        self.inner.adjust(kind, amount)


def _hammer(vlm: OpenAIVLM, n: int, threads: int, bucket=None) -> None:
    def worker(k: int) -> None:
        with limits.limited(rate=bucket):  # as a run's episode thread gets it
            for i in range(n):
                assert vlm.ask(replace(example("query_classification"), repeat=k * 1000 + i)).valid

    ts = [threading.Thread(target=worker, args=(k,)) for k in range(threads)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()


# Sends are let through by the bucket (checked exactly, give or take the one a thread notes late);
# they reach the server up to one per sending thread out of step (connection pool, scheduling).


def test_threads_sharing_a_bucket_file_stay_within_the_rate(tmp_path: Path) -> None:
    limit = RateLimit(rpm=1200, path=str(tmp_path / "rate.sqlite"), burst_s=0.25)  # 20/s, 5 at once
    bucket = Recording(ratelimit.open_bucket(limit))
    with FakeOpenAIServer(scripted(OK)) as server:
        vlm = OpenAIVLM(base_url=server.base_url, cache=None, backoff_base=0)
        _hammer(vlm, n=4, threads=8, bucket=bucket)
    assert len(bucket.times) == len(server.requests) == 32
    assert within_bucket(bucket.times, rate=20.0, burst=5.0)
    assert within_bucket([r.time for r in server.requests], rate=20.0, burst=5.0, slack=8)
    assert vlm.rate_wait_s > 0


def test_an_instance_limit_applies_without_a_run(tmp_path: Path) -> None:
    with FakeOpenAIServer(scripted(OK)) as server:
        vlm = OpenAIVLM(base_url=server.base_url, cache=None, backoff_base=0,
                        rate_limit=RateLimit(rpm=1200, burst_s=0.25))  # buckets in this process
        _hammer(vlm, n=3, threads=6)
    assert len(server.requests) == 18 and vlm.rate_wait_s > 0
    assert within_bucket([r.time for r in server.requests], rate=20.0, burst=5.0, slack=6)


def _process(url: str, path: str, n: int, threads: int, out: str) -> None:
    import os

    os.environ["OPENAI_API_KEY"] = "sk-test-RATE-0123456789"
    limit = RateLimit(rpm=1200, path=path, burst_s=0.25)
    bucket = Recording(ratelimit.open_bucket(limit))
    _hammer(OpenAIVLM(base_url=url, cache=None, backoff_base=0), n, threads, bucket)
    Path(out).write_text("\n".join(repr(t) for t in bucket.times))


def test_processes_sharing_the_run_folder_bucket_stay_within_the_rate(tmp_path: Path) -> None:
    path = str(tmp_path / "vlm-rate.sqlite")
    ctx = mp.get_context("spawn")
    outs = [str(tmp_path / f"times{i}.txt") for i in range(2)]
    with FakeOpenAIServer(scripted(OK)) as server:
        procs = [ctx.Process(target=_process, args=(server.base_url, path, 4, 3, out)) for out in outs]
        for p in procs:
            p.start()
        for p in procs:
            p.join(120)
        assert [p.exitcode for p in procs] == [0, 0]
    times = [float(t) for out in outs for t in Path(out).read_text().split()]
    assert len(times) == len(server.requests) == 24
    assert within_bucket(times, rate=20.0, burst=5.0)
    assert within_bucket([r.time for r in server.requests], rate=20.0, burst=5.0, slack=6)


def test_tokens_per_minute_are_corrected_with_real_usage(tmp_path: Path) -> None:
    """The estimate (~450 tokens) is taken before a call and 120 real tokens after: the run is limited
    by what the server counts, 120 a call."""
    limit = RateLimit(tpm=60 * 1200, path=str(tmp_path / "rate.sqlite"), burst_s=0.5)  # 1200/s, 600 held
    q = example("query_classification")
    from cgb.perception.prompts import render_prompt

    spec = render_prompt(q)
    est = estimate_tokens([spec.system, spec.text], [], "high")
    assert 300 < est < 600
    bucket = Recording(ratelimit.open_bucket(limit))
    with FakeOpenAIServer(scripted(OK)) as server:  # 100 prompt + 20 completion tokens a call
        vlm = OpenAIVLM(base_url=server.base_url, cache=None, backoff_base=0)
        _hammer(vlm, n=5, threads=6, bucket=bucket)
    assert len(bucket.times) == 30
    # In calls of 120 tokens: 600 held + 1200/s, plus the estimates of calls still in flight.
    assert within_bucket(bucket.times, rate=1200 / 120, burst=(600 + 6 * est) / 120)
    span = max(bucket.times) - min(bucket.times)
    assert len(bucket.times) > 600 / est + 1200 / est * span + 3  # more calls than uncorrected estimates allow
    levels = dict((k, lv) for k, lv, _ in __import__("sqlite3").connect(limit.path).execute(
        "SELECT kind, level, t FROM buckets"))
    assert levels["tokens"] > -est  # the estimates were given back: no debt piles up


def test_a_wait_past_the_sample_deadline_raises_instead_of_sleeping(tmp_path: Path, monkeypatch) -> None:
    slept: list[float] = []
    monkeypatch.setattr(ratelimit.time, "sleep", slept.append)
    bucket = SQLiteBucket(RateLimit(rpm=1), tmp_path / "rate.sqlite")  # one request a minute
    assert ratelimit.wait_for(bucket, {"requests": 1}) == 0.0
    with limits.limited(sample_timeout=5.0), pytest.raises(limits.SampleTimeout, match="rate limit"):
        ratelimit.wait_for(bucket, {"requests": 1}, "VLM request")
    assert slept == []


def test_a_broken_bucket_file_lets_requests_through_with_one_warning(tmp_path: Path, caplog) -> None:
    path = tmp_path / "rate.sqlite"
    bucket = SQLiteBucket(RateLimit(rpm=60), path)
    path.write_bytes(b"not a database" * 100)
    with caplog.at_level("WARNING"):
        assert bucket.take({"requests": 1}) == 0.0
        assert bucket.take({"requests": 1}) == 0.0
    assert caplog.text.count("rate limit") == 1
