"""Retry delays: full jitter, the server's retry-after-ms / Retry-After, and the time limits."""

from __future__ import annotations

import email.utils
import threading

import pytest

from cgb import limits
from cgb.perception.backoff import Backoff, retry_after
from cgb.perception.openai_vlm import OpenAIVLM
from cgb.perception.questions import VLMError
from tests.perception.fake_openai import FakeOpenAIServer, error_body, scripted
from tests.perception.question_samples import example

OK = '{"object_id": 1}'


@pytest.fixture(autouse=True)
def _key(monkeypatch) -> None:
    monkeypatch.setenv("OPENAI_API_KEY", "sk-test-BACKOFF-0123456789")


@pytest.fixture
def sleeps(monkeypatch) -> list[tuple[int, float]]:
    """(thread, seconds) of every retry delay, without sleeping."""
    out: list[tuple[int, float]] = []
    lock = threading.Lock()

    def record(seconds: float) -> None:
        with lock:
            out.append((threading.get_ident(), seconds))

    monkeypatch.setattr("cgb.perception.openai_vlm.time.sleep", record)
    return out


def test_retry_after_forms() -> None:
    assert retry_after({"retry-after-ms": "250", "retry-after": "5"}) == 0.25  # ms wins: it is more precise
    assert retry_after({"retry-after": "2"}) == 2.0
    assert retry_after({"retry-after": "1.5"}) == 1.5
    now = 1_700_000_000.0
    date = email.utils.formatdate(now + 30, usegmt=True)
    assert retry_after({"retry-after": date}, now=now) == pytest.approx(30.0)
    assert retry_after({"retry-after": email.utils.formatdate(now - 30, usegmt=True)}, now=now) == 0.0
    assert retry_after({"retry-after": "soon"}) is None
    assert retry_after({"retry-after-ms": "x", "retry-after": "3"}) == 3.0
    assert retry_after({}) is None and retry_after(None) is None
    assert retry_after({"retry-after": "-4"}) == 0.0


def test_full_jitter_is_bounded_seeded_and_spread() -> None:
    a, b = Backoff(1.0, 8.0, seed=3), Backoff(1.0, 8.0, seed=3)
    seq = [a.delay(k) for k in range(6)]
    assert seq == [b.delay(k) for k in range(6)]  # seeded: reproducible
    assert all(0 <= d <= min(8.0, 2.0 ** k) for k, d in enumerate(seq))
    draws = [Backoff(1.0, 8.0, seed=s).delay(3) for s in range(50)]
    assert len(set(draws)) == 50 and min(draws) < 2.0 < max(draws)  # spread over [0, 8]
    assert all(2.0 <= Backoff(1.0, 60.0).delay(0, 2.0) <= 3.0 for _ in range(20))  # server wait + jitter
    assert Backoff(1.0, 1.5).delay(5, 30.0) == 1.5  # capped
    assert Backoff(0.0, 60.0).delay(4) == 0.0 and Backoff(0.0, 60.0).delay(4, 0.75) == 0.75
    unseeded = [Backoff().delay(2) for _ in range(10)]
    assert len(set(unseeded)) == 10  # each instance has a generator of its own


def test_retry_after_ms_is_honoured(sleeps) -> None:
    limited = (*error_body(429), {"retry-after-ms": "250", "Retry-After": "5"})
    with FakeOpenAIServer(scripted(limited, OK)) as server:
        vlm = OpenAIVLM(base_url=server.base_url, cache=None, backoff_base=0.0)
        assert vlm.ask(example("box_choice")).box_index == 1
    assert [d for _, d in sleeps] == [0.25]


def test_retry_after_as_an_http_date_is_honoured(sleeps) -> None:
    import time

    date = email.utils.formatdate(time.time() + 20, usegmt=True)
    with FakeOpenAIServer(scripted((*error_body(503), {"Retry-After": date}), OK)) as server:
        OpenAIVLM(base_url=server.base_url, cache=None, backoff_base=0.0).ask(example("box_choice"))
    ((_, delay),) = sleeps
    assert 17.0 < delay <= 20.0  # a date has whole seconds


def test_threads_told_the_same_wait_do_not_retry_in_lockstep(sleeps) -> None:
    """Eight episodes hit by one 429 (Retry-After: 1) each wait 1 s plus a jitter of their own."""
    n = 8
    seen: dict[str, int] = {}
    lock = threading.Lock()

    def respond(body):
        with lock:  # each episode's first request is rate limited, its retry answered
            key = body["messages"][1]["content"][0]["text"]
            seen[key] = seen.get(key, 0) + 1
            first = seen[key] == 1
        return (*error_body(429), {"Retry-After": "1"}) if first else OK

    questions = [example("box_choice") for _ in range(n)]
    for i, q in enumerate(questions):
        q.query = f"the chair number {i}"
    start = threading.Barrier(n)
    with FakeOpenAIServer(respond) as server:
        def episode(q):
            vlm = OpenAIVLM(base_url=server.base_url, cache=None, backoff_base=1.0)  # the default base
            start.wait()
            assert vlm.ask(q).box_index == 1

        threads = [threading.Thread(target=episode, args=(q,)) for q in questions]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    delays = [d for _, d in sleeps]
    assert len(delays) == n and len({t for t, _ in sleeps}) == n
    assert all(1.0 <= d <= 2.0 for d in delays)
    assert len(set(delays)) == n  # no two threads come back at the same moment


def test_a_server_wait_beyond_the_sample_budget_is_not_slept(sleeps) -> None:
    with FakeOpenAIServer(scripted((*error_body(429), {"Retry-After": "30"}))) as server:
        vlm = OpenAIVLM(base_url=server.base_url, cache=None, backoff_base=0.0, backoff_max=60.0)
        with limits.limited(sample_timeout=5.0), pytest.raises(VLMError, match="1 attempts"):
            vlm.ask(example("box_choice"))
    assert sleeps == [] and len(server.requests) == 1
