"""OpenAIVLM against a fault-injecting local server: every fault is retried, bounded or reported."""

from __future__ import annotations

import json
import logging
import sqlite3
import time
from pathlib import Path

import pytest

from cgb import limits
from cgb.perception.cache import ResponseCache
from cgb.perception.openai_vlm import OpenAIVLM, VLMAuthError
from cgb.perception.questions import VLMError
from tests.perception.fake_openai import (
    FAULT_MODES,
    FakeOpenAIServer,
    by_kind,
    error_body,
    fault,
    scripted,
)
from tests.perception.question_samples import example

SECRET = "sk-test-FAULTS-0123456789abcdef"
OK = '{"object_id": 1}'


@pytest.fixture(autouse=True)
def _key(monkeypatch) -> None:
    monkeypatch.setenv("OPENAI_API_KEY", SECRET)


def make_vlm(server: FakeOpenAIServer, **kw) -> OpenAIVLM:
    kw.setdefault("cache", None)
    kw.setdefault("timeout", 2.0)
    return OpenAIVLM(base_url=server.base_url, backoff_base=0.0, **kw)


# Faults a retry gets past: the second request succeeds.
RETRIED = ["5xx", "429", "reset", "invalid_json", "html", "empty_choices"]


@pytest.mark.parametrize("mode", RETRIED)
def test_fault_is_retried_then_answered(mode: str, tmp_path: Path) -> None:
    db = tmp_path / "vlm.sqlite"
    with FakeOpenAIServer(scripted(fault(mode, retry_after=0), OK)) as server:
        vlm = make_vlm(server, cache=db)
        answer = vlm.ask(example("box_choice"))
    assert answer.valid and answer.box_index == 1
    assert len(server.requests) == 2
    cache = ResponseCache(db)
    assert len(cache) == 1  # only the well-formed answer


@pytest.mark.parametrize("mode", ["invalid_json", "html", "empty_choices", "5xx", "reset"])
def test_persistent_fault_is_a_clear_error_and_never_cached(mode: str, tmp_path: Path) -> None:
    db = tmp_path / "vlm.sqlite"
    with FakeOpenAIServer(scripted(fault(mode))) as server:
        vlm = make_vlm(server, cache=db, max_retries=2)
        with pytest.raises(VLMError) as info:
            vlm.ask(example("box_choice"))
        url = server.base_url
    message = str(info.value)
    assert url in message and "3 attempts" in message and SECRET not in message
    assert len(server.requests) == 3
    assert len(ResponseCache(db)) == 0
    # A rerun asks again instead of reading a cached "".
    with FakeOpenAIServer(scripted(OK)) as server:
        assert make_vlm(server, cache=db).ask(example("box_choice")).box_index == 1


def test_error_messages_per_fault() -> None:
    expect = {"invalid_json": "not valid JSON", "html": "not a chat completion", "empty_choices": "no choices"}
    for mode, words in expect.items():
        with FakeOpenAIServer(scripted(fault(mode))) as server:
            with pytest.raises(VLMError, match=words):
                make_vlm(server, max_retries=0).ask(example("compare"))


def test_billed_malformed_reply_is_counted() -> None:
    with FakeOpenAIServer(scripted(fault("empty_choices"), OK)) as server:
        vlm = make_vlm(server)
        answer = vlm.ask(example("box_choice"))
    assert answer.usage.prompt_tokens == 100  # the answer's own call
    assert vlm.unanswered.prompt_tokens == 100 and vlm.unanswered.cost_usd > 0  # the rejected reply
    assert vlm.total.prompt_tokens == 200


def test_hang_is_bounded_by_the_request_timeout() -> None:
    with FakeOpenAIServer(scripted(fault("hang", seconds=30))) as server:
        t0 = time.monotonic()
        with pytest.raises(VLMError, match="timeout"):
            make_vlm(server, timeout=0.3, max_retries=1).ask(example("compare"))
        elapsed = time.monotonic() - t0
    assert len(server.requests) == 2
    assert elapsed < 10  # 2 x 0.3 s plus slack; unbounded it would be 60 s


def test_trickle_is_bounded_in_total() -> None:
    """One byte every 0.1 s never trips a 0.5 s read timeout; the request deadline does."""
    with FakeOpenAIServer(scripted(fault("trickle", seconds=0.1, text=OK))) as server:
        t0 = time.monotonic()
        with pytest.raises(VLMError, match="timeout"):
            make_vlm(server, timeout=0.5, max_retries=1).ask(example("box_choice"))
        elapsed = time.monotonic() - t0
    assert elapsed < 10  # the ~400-byte reply would take ~40 s


def test_slow_but_steady_trickle_within_the_deadline_is_read() -> None:
    with FakeOpenAIServer(scripted(fault("trickle", seconds=0.0005, text=OK))) as server:
        assert make_vlm(server, timeout=20).ask(example("box_choice")).box_index == 1


def test_run_request_timeout_overrides_the_backend() -> None:
    with FakeOpenAIServer(scripted(fault("hang", seconds=30))) as server:
        vlm = make_vlm(server, timeout=60, max_retries=0)
        t0 = time.monotonic()
        with limits.limited(request_timeout=0.3), pytest.raises(VLMError, match="timeout after 0.3 s"):
            vlm.ask(example("compare"))
    assert time.monotonic() - t0 < 10


def test_sample_deadline_stops_retries() -> None:
    with FakeOpenAIServer(scripted(fault("hang", seconds=30))) as server:
        vlm = make_vlm(server, timeout=60, max_retries=4)
        t0 = time.monotonic()
        with limits.limited(sample_timeout=0.5), pytest.raises(limits.SampleTimeout, match="0.5 s"):
            vlm.ask(example("compare"))
    assert time.monotonic() - t0 < 10
    assert len(server.requests) == 1


@pytest.mark.parametrize("status", [401, 403])
def test_refused_key_is_fatal_and_not_retried(status: int) -> None:
    with FakeOpenAIServer(scripted(error_body(status, f"bad key {SECRET}"))) as server:
        with pytest.raises(VLMAuthError) as info:
            make_vlm(server).ask(example("compare"))
    assert info.value.fatal and str(status) in str(info.value) and SECRET not in str(info.value)
    assert len(server.requests) == 1


def test_missing_key_is_fatal(monkeypatch) -> None:
    monkeypatch.delenv("OPENAI_API_KEY")
    with pytest.raises(VLMAuthError, match="OPENAI_API_KEY"):
        OpenAIVLM(cache=None).ask(example("compare"))


def test_key_echoed_in_a_400_is_scrubbed(tmp_path: Path, caplog) -> None:
    with caplog.at_level(logging.DEBUG), FakeOpenAIServer(scripted(fault("echo_key"))) as server:
        with pytest.raises(VLMError, match="HTTP 400") as info:
            make_vlm(server, cache=tmp_path / "c.sqlite").ask(example("compare"))
    assert "Bearer" in str(info.value) and SECRET not in str(info.value)
    assert SECRET not in caplog.text
    for f in tmp_path.iterdir():
        assert SECRET.encode() not in f.read_bytes()


def test_every_fault_mode_has_a_test() -> None:
    covered = set(RETRIED) | {"hang", "trickle", "echo_key"}
    assert covered == set(FAULT_MODES)


# -- the response cache -------------------------------------------------------------


def test_corrupt_cache_warns_once_and_calls_go_on(tmp_path: Path, caplog) -> None:
    db = tmp_path / "vlm.sqlite"
    db.write_bytes(b"this is not a database" * 100)
    with caplog.at_level(logging.WARNING), FakeOpenAIServer(scripted(OK)) as server:
        for _ in range(3):  # three samples, each with its own backend instance
            assert make_vlm(server, cache=db).ask(example("box_choice")).box_index == 1
    assert len(server.requests) == 3
    assert caplog.text.count("response cache") == 1


def test_cache_that_cannot_be_created_warns_once(tmp_path: Path, caplog) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with caplog.at_level(logging.WARNING), FakeOpenAIServer(scripted(OK)) as server:
        for _ in range(2):
            assert make_vlm(server, cache=blocker / "vlm.sqlite").ask(example("box_choice")).valid
    assert caplog.text.count("response cache") == 1


def test_read_only_cache_warns_once_and_calls_go_on(tmp_path: Path, caplog, monkeypatch) -> None:
    db = tmp_path / "vlm.sqlite"
    ResponseCache(db)

    def read_only(self, *a, **k):
        raise sqlite3.OperationalError("attempt to write a readonly database")

    monkeypatch.setattr(ResponseCache, "put", read_only)
    with caplog.at_level(logging.WARNING), FakeOpenAIServer(scripted(OK)) as server:
        for _ in range(3):
            assert make_vlm(server, cache=db).ask(example("box_choice")).box_index == 1
    assert caplog.text.count("readonly") == 1


@pytest.mark.skipif(__import__("os").geteuid() == 0, reason="root writes read-only files")
def test_read_only_cache_file(tmp_path: Path, caplog) -> None:
    db = tmp_path / "vlm.sqlite"
    ResponseCache(db)
    db.chmod(0o444)
    tmp_path.chmod(0o555)
    try:
        with caplog.at_level(logging.WARNING), FakeOpenAIServer(scripted(OK)) as server:
            for _ in range(2):
                assert make_vlm(server, cache=db).ask(example("box_choice")).valid
    finally:
        tmp_path.chmod(0o755)
    assert caplog.text.count("response cache") == 1


# -- malformed 200 replies are never cached, never an answer -------------------------------

# Replies a server sends with HTTP 200 that do not parse into a box-choice answer.
MALFORMED = {
    "prose": "I think it is the chair on the left.",
    "truncated": '{"object_id": 1',
    "wrong_fields": '{"answer": "the chair on the left", "confidence": 0.9}',
    "empty_object": "{}",
    "junk_megabytes": '{"object_id": 1, "x": "' + "junk " * 1_000_000 + '"}',
}


@pytest.mark.parametrize("name", sorted(MALFORMED))
def test_malformed_reply_is_retried_then_answered_and_only_the_answer_cached(name: str, tmp_path: Path) -> None:
    db = tmp_path / "vlm.sqlite"
    with FakeOpenAIServer(scripted(MALFORMED[name], OK)) as server:
        vlm = make_vlm(server, cache=db)
        answer = vlm.ask(example("box_choice"))
    assert answer.valid and answer.box_index == 1
    assert len(server.requests) == 2  # the malformed reply was sent again, as is
    assert server.requests[0].body == server.requests[1].body
    assert len(ResponseCache(db)) == 1
    assert vlm.unanswered.prompt_tokens == 100  # the malformed reply was billed, not answered


@pytest.mark.parametrize("name", sorted(MALFORMED))
def test_persistently_malformed_replies_fail_and_a_fixed_server_is_asked_again(name: str, tmp_path: Path) -> None:
    db = tmp_path / "vlm.sqlite"
    with FakeOpenAIServer(scripted(MALFORMED[name])) as server:
        with pytest.raises(VLMError, match="no usable reply after 3 attempts") as info:
            make_vlm(server, cache=db, max_retries=2).ask(example("box_choice"))
    assert len(server.requests) == 3 and "box_choice answer" in str(info.value)
    assert len(str(info.value)) < 600  # megabytes of junk do not end up in the message
    assert len(ResponseCache(db)) == 0
    with FakeOpenAIServer(scripted(OK)) as server:  # the server is fixed: the rerun asks it
        assert make_vlm(server, cache=db).ask(example("box_choice")).box_index == 1
    assert len(server.requests) == 1 and len(ResponseCache(db)) == 1


def test_a_malformed_entry_in_an_old_cache_is_asked_again(tmp_path: Path) -> None:
    db = tmp_path / "vlm.sqlite"
    with FakeOpenAIServer(scripted(OK)) as server:
        vlm = make_vlm(server, cache=db)
        vlm.ask(example("box_choice"))
        con = sqlite3.connect(db)
        with con:
            con.execute("UPDATE responses SET text = ?", ("not json",))  # what the old code kept
        con.close()
        again = make_vlm(server, cache=db).ask(example("box_choice"))
    assert again.valid and not again.usage.cached and len(server.requests) == 2


def test_a_key_echoed_in_an_answer_reaches_no_cache_answer_or_trace(tmp_path: Path) -> None:
    db = tmp_path / "vlm.sqlite"
    reply = json.dumps({"reasoning": f"you sent Bearer {SECRET}", "target_image_id": 7,
                        "extended_description_withposition": f"the chair, key {SECRET}"})
    with FakeOpenAIServer(scripted(reply)) as server:
        vlm = make_vlm(server, cache=db)
        answer = vlm.ask(example("image_selection"))
        cached = make_vlm(server, cache=db).ask(example("image_selection"))
    assert answer.valid and answer.image_id == 7 and cached.usage.cached
    for a in (answer, cached):
        assert SECRET not in repr(a) and "***" in a.raw and a.description == "the chair, key ***"
    for f in tmp_path.iterdir():
        assert SECRET.encode() not in f.read_bytes()


def test_a_run_whose_replies_are_all_malformed_fails_every_sample_and_reruns(tmp_path: Path) -> None:
    """'6 run (0 failed)' with every answer invalid was the old outcome; now each sample is a
    recorded failure naming the malformed reply, and a rerun against the fixed server asks again."""
    from cgb.run.runner import RunConfig, run
    from cgb.run.store import ResultStore
    from tests.run.benchfix import SIZE, make_bench

    bench = make_bench(tmp_path / "bench")
    db = tmp_path / "vlm.sqlite"

    def cfg(url: str) -> RunConfig:
        return RunConfig(bench=bench, out=tmp_path / "run", method="tests.run.benchfix:AskTwice",
                         perception={"base_url": url, "cache": str(db)}, render_size=SIZE, workers=0,
                         perception_factory="tests.run.benchfix:openai_perception")

    replies = {"query_classification": '{"verifiable": false}', "relation_parsing": '{"reasoning": "near"}'}
    with FakeOpenAIServer(scripted('{"foo": "bar"}')) as server:
        o = run(cfg(server.base_url), progress=False)
        assert (o.done, o.failed) == (6, 6)
        rows = ResultStore(tmp_path / "run" / "results.sqlite").rows()
        assert all(r["status"] == "failed" and "no usable reply after 2 attempts" in r["error"]
                   and "the field" in r["error"] for r in rows)
        assert all(r["vlm_calls"] == 0 and r["prompt_tokens"] == 200 for r in rows)  # billed, unanswered
        assert len(ResponseCache(db)) == 0
        server.responder = by_kind(replies)  # the server is fixed
        sent = len(server.requests)
        o = run(cfg(server.base_url), progress=False)
        assert (o.done, o.failed) == (6, 0) and len(server.requests) - sent == 12
