"""Fault probes of the chat-completions VLM client: malformed replies, leaked keys, refused formats,
rate limits and retry timing, each against the fake server of ``tests.perception.fake_openai``.

Each probe takes a fresh ``tmp_path`` and raises ``AssertionError`` when the fault is not handled.
"""

from __future__ import annotations

import json
import os
import sqlite3
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from unittest import mock

from tests.perception.fake_openai import (
    FakeOpenAIServer,
    by_kind,
    error_body,
    fault,
    scripted,
    without_json_schema,
)
from tests.perception.question_samples import example
from tests.run.benchfix import SIZE, make_bench

SECRET = "sk-probe-SECRET-0123456789abcdef"
OK = '{"object_id": 1}'


@contextmanager
def _key() -> Iterator[None]:
    old = os.environ.get("OPENAI_API_KEY")
    os.environ["OPENAI_API_KEY"] = SECRET
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("OPENAI_API_KEY", None)
        else:
            os.environ["OPENAI_API_KEY"] = old


def _vlm(server, **kw):
    from cgb.perception.openai_vlm import OpenAIVLM

    kw.setdefault("cache", None)
    kw.setdefault("max_retries", 2)
    return OpenAIVLM(base_url=server.base_url, backoff_base=0.0, timeout=5.0, **kw)


def _malformed_then_fixed(tmp_path: Path, reply: str) -> None:
    """A server answering ``reply`` (HTTP 200) fails the call and caches nothing; fixed, it is asked."""
    from cgb.perception.cache import ResponseCache
    from cgb.perception.questions import VLMError

    db = tmp_path / "vlm.sqlite"
    with _key(), FakeOpenAIServer(scripted(reply)) as server:
        try:
            answer = _vlm(server, cache=db).ask(example("box_choice"))
        except VLMError as exc:
            assert len(str(exc)) < 600, "the error repeats the reply"
        else:
            raise AssertionError(f"a malformed reply became an answer (valid={answer.valid})")
        assert len(server.requests) == 3, f"{len(server.requests)} requests, not 3 (retried twice)"
        server.responder = scripted(OK)  # the server is fixed
        sent = len(server.requests)
        answer = _vlm(server, cache=db).ask(example("box_choice"))
        assert len(server.requests) == sent + 1, "the rerun sent no request: a malformed reply was cached"
    assert answer.valid and answer.box_index == 1
    assert len(ResponseCache(db)) == 1


def malformed_prose(tmp_path: Path) -> None:
    """A 200 reply that is prose, not JSON, is cached or counted as an answer."""
    _malformed_then_fixed(tmp_path, "I believe it is the chair on the left.")


def malformed_truncated_json(tmp_path: Path) -> None:
    """A 200 reply with JSON cut off before its first field is cached or counted as an answer."""
    _malformed_then_fixed(tmp_path, '{"object_id": 1')


def malformed_wrong_fields(tmp_path: Path) -> None:
    """A 200 reply whose JSON has none of the answer's fields is cached or counted as an answer."""
    _malformed_then_fixed(tmp_path, '{"answer": "left", "confidence": 0.8}')


def malformed_megabytes_of_junk(tmp_path: Path) -> None:
    """A 200 reply of 5 MB of junk is parsed, cached or repeated in the error."""
    _malformed_then_fixed(tmp_path, '{"object_id": 1, "junk": "' + "x" * 5_000_000 + '"}')


def malformed_run_reports_failures(tmp_path: Path) -> None:
    """A run whose every reply is malformed says '6 run (0 failed)', and a rerun asks nothing."""
    from cgb.run.runner import RunConfig, run
    from cgb.run.store import ResultStore

    bench = make_bench(tmp_path / "bench")
    with _key(), FakeOpenAIServer(scripted("Sorry, I cannot help with that.")) as server:
        cfg = RunConfig(bench=bench, out=tmp_path / "run", method="tests.run.benchfix:AskTwice",
                        perception={"base_url": server.base_url, "cache": str(tmp_path / "vlm.sqlite")},
                        perception_factory="tests.run.benchfix:openai_perception", render_size=SIZE, workers=0)
        o = run(cfg, progress=False)
        assert (o.done, o.failed) == (6, 6), f"{o.done} run ({o.failed} failed)"
        errors = {r["error"] for r in ResultStore(tmp_path / "run" / "results.sqlite").rows()}
        assert all("not JSON" in e for e in errors), errors
        server.responder = by_kind({"query_classification": '{"verifiable": true}',
                                    "relation_parsing": '{"reasoning": "near"}'})
        sent = len(server.requests)
        o = run(cfg, progress=False)
        assert (o.done, o.failed) == (6, 0) and len(server.requests) - sent == 12, "the rerun did not ask again"


def key_echoed_in_answer(tmp_path: Path) -> None:
    """A server echoing the API key inside a valid answer gets the key into the cache or the answer."""

    reply = json.dumps({"reasoning": f"Authorization: Bearer {SECRET}", "target_image_id": 7,
                        "extended_description_withposition": f"the chair ({SECRET})"})
    with _key(), FakeOpenAIServer(scripted(reply)) as server:
        answer = _vlm(server, cache=tmp_path / "vlm.sqlite").ask(example("image_selection"))
        again = _vlm(server, cache=tmp_path / "vlm.sqlite").ask(example("image_selection"))
    assert answer.valid and again.usage.cached
    for a in (answer, again):
        assert SECRET not in repr(a), "the key is in the answer"
    for f in tmp_path.iterdir():
        assert SECRET.encode() not in f.read_bytes(), f"the key is in {f.name}"


def key_echoed_in_error(tmp_path: Path) -> None:
    """A 400 whose message repeats the Authorization header puts the key into the error or the cache."""
    from cgb.perception.questions import VLMError

    with _key(), FakeOpenAIServer(scripted(fault("echo_key"))) as server:
        try:
            _vlm(server, cache=tmp_path / "vlm.sqlite").ask(example("compare"))
        except VLMError as exc:
            assert SECRET not in str(exc), "the key is in the error"
        else:
            raise AssertionError("a 400 became an answer")
    for f in tmp_path.iterdir():
        assert SECRET.encode() not in f.read_bytes(), f"the key is in {f.name}"


def json_schema_requested(tmp_path: Path) -> None:
    """Requests ask for json_object only, not the answer's JSON schema."""

    with _key(), FakeOpenAIServer(scripted(OK)) as server:
        _vlm(server).ask(example("box_choice"))
    fmt = server.requests[0].body.get("response_format") or {}
    assert fmt.get("type") == "json_schema", f"response_format {fmt}"
    spec = fmt["json_schema"]
    assert spec.get("strict") is True and "object_id" in spec["schema"]["required"]


def json_schema_refused(tmp_path: Path) -> None:
    """A server refusing json_schema fails every call, or is sent it again on every call."""

    with _key(), FakeOpenAIServer(without_json_schema(scripted(OK))) as server:
        vlms = [_vlm(server, max_retries=0) for _ in range(4)]
        answers = [v.ask(example("box_choice")) for v in vlms]
    assert all(a.valid for a in answers), "a call failed"
    kinds = [(r.body.get("response_format") or {}).get("type") for r in server.requests]
    assert kinds.count("json_schema") == 1, f"json_schema sent {kinds.count('json_schema')} times"
    assert vlms[0].format_note and all(v.response_formats == {"json_object": 1} for v in vlms), \
        "the fallback is not recorded"


def retry_after_ms(tmp_path: Path) -> None:
    """A 429's retry-after-ms is ignored (the client waits its own backoff or the seconds header)."""

    sleeps: list[float] = []
    limited = (*error_body(429), {"retry-after-ms": "300", "Retry-After": "7"})
    with _key(), FakeOpenAIServer(scripted(limited, OK)) as server, \
            mock.patch("cgb.perception.openai_vlm.time.sleep", sleeps.append):
        _vlm(server).ask(example("box_choice"))
    assert sleeps == [0.3], f"waited {sleeps}"


def backoff_in_lockstep(tmp_path: Path) -> None:
    """Threads rate limited together retry after identical delays (no jitter)."""

    seen: set[str] = set()
    lock = threading.Lock()

    def respond(body):
        text = body["messages"][1]["content"][0]["text"]
        with lock:
            first = text not in seen
            seen.add(text)
        return (*error_body(429), {"Retry-After": "1"}) if first else OK

    sleeps: list[float] = []
    questions = [example("box_choice") for _ in range(6)]
    for i, q in enumerate(questions):
        q.query = f"chair {i}"
    with _key(), FakeOpenAIServer(respond) as server, \
            mock.patch("cgb.perception.openai_vlm.time.sleep", sleeps.append):
        from cgb.perception.openai_vlm import OpenAIVLM

        threads = [threading.Thread(target=OpenAIVLM(base_url=server.base_url, cache=None).ask, args=(q,))
                   for q in questions]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    assert len(sleeps) == 6, f"{len(sleeps)} retries"
    assert len(set(sleeps)) == 6, f"delays {sorted(sleeps)}"


def rate_limit_shared(tmp_path: Path) -> None:
    """Threads of a run with --rpm send a burst larger than the bucket (no client-side limit)."""
    from cgb import limits
    from cgb.perception.ratelimit import RateLimit, open_bucket

    bucket = open_bucket(RateLimit(rpm=1200, path=str(tmp_path / "vlm-rate.sqlite"), burst_s=0.25))  # 20/s, 5
    with _key(), FakeOpenAIServer(scripted('{"verifiable": true}')) as server:
        vlm = _vlm(server)

        def episode(k: int) -> None:
            with limits.limited(rate=bucket):
                for i in range(3):
                    vlm.ask(replace(example("query_classification"), repeat=10 * k + i))

        threads = [threading.Thread(target=episode, args=(k,)) for k in range(8)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    t = sorted(r.time for r in server.requests)
    assert len(t) == 24
    worst = max(j - i + 1 - (5 + 20 * (t[j] - t[i])) for i in range(len(t)) for j in range(i, len(t)))
    assert worst <= 8, f"{worst:.1f} requests above the bucket's burst and rate"
    con = sqlite3.connect(tmp_path / "vlm-rate.sqlite")
    assert con.execute("SELECT COUNT(*) FROM buckets").fetchone()[0] == 1


def rate_wait_past_deadline(tmp_path: Path) -> None:
    """Waiting for the rate limit sleeps past the sample's time budget."""
    from cgb import limits
    from cgb.perception import ratelimit

    bucket = ratelimit.SQLiteBucket(ratelimit.RateLimit(rpm=1), tmp_path / "rate.sqlite")
    ratelimit.wait_for(bucket, {"requests": 1})
    slept: list[float] = []
    with mock.patch.object(ratelimit.time, "sleep", slept.append), limits.limited(sample_timeout=3.0):
        try:
            ratelimit.wait_for(bucket, {"requests": 1})
        except limits.SampleTimeout:
            pass
        else:
            raise AssertionError("the wait returned without the bucket admitting the request")
    assert not slept, f"slept {slept}"


PROBES = [
    malformed_prose, malformed_truncated_json, malformed_wrong_fields, malformed_megabytes_of_junk,
    malformed_run_reports_failures, key_echoed_in_answer, key_echoed_in_error, json_schema_requested,
    json_schema_refused, retry_after_ms, backoff_in_lockstep, rate_limit_shared, rate_wait_past_deadline,
]
