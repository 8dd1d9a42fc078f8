"""OpenAIVLM against a real local chat-completions server (FakeOpenAIServer)."""

from __future__ import annotations

import base64
import io
import json
import logging
import pickle
import time
from dataclasses import replace
from pathlib import Path

import pytest
from PIL import Image

from cgb.perception.cache import ResponseCache
from cgb.perception.openai_vlm import OpenAIVLM
from cgb.perception.questions import VisionLanguageModel, VLMError, ask_with_feedback
from tests.perception.fake_openai import FakeOpenAIServer, by_kind, error_body, kind_of, scripted
from tests.perception.question_samples import KINDS, example

SECRET = "sk-test-SECRET-0123456789abcdef"


@pytest.fixture(autouse=True)
def _key(monkeypatch) -> None:
    monkeypatch.setenv("OPENAI_API_KEY", SECRET)


def make_vlm(server: FakeOpenAIServer, tmp_path: Path | None = None, **kw) -> OpenAIVLM:
    kw.setdefault("cache", None if tmp_path is None else tmp_path / "vlm.sqlite")
    return OpenAIVLM(base_url=server.base_url, backoff_base=0.0, **kw)


def test_request_contents() -> None:
    with FakeOpenAIServer(scripted('{"target_image_id": 12}')) as server:
        vlm = make_vlm(server, detail="low")
        assert isinstance(vlm, VisionLanguageModel)
        assert vlm.name == "openai:gpt-4.1-2025-04-14/low"
        answer = vlm.ask(example("image_selection"))
    assert answer.valid and answer.image_id == 12
    (req,) = server.requests
    assert req.path == "/v1/chat/completions"
    body = req.body
    assert body["model"] == "gpt-4.1-2025-04-14"
    assert body["temperature"] == pytest.approx(0.1) and body["top_p"] == pytest.approx(0.3)
    fmt = body["response_format"]  # the answer's JSON schema, strict (OpenAI and vLLM take this shape)
    assert fmt["type"] == "json_schema" and set(fmt) == {"type", "json_schema"}
    assert fmt["json_schema"]["name"] == "cgb_image_selection" and fmt["json_schema"]["strict"] is True
    assert fmt["json_schema"]["schema"]["properties"]["target_image_id"] == {"type": "integer"}
    assert body["messages"][0]["role"] == "system"
    assert req.headers.get("authorization") == f"Bearer {SECRET}"
    images = req.image_urls
    assert len(images) == 1 and images[0]["detail"] == "low"
    url = images[0]["url"]
    assert url.startswith("data:image/jpeg;base64,")
    img = Image.open(io.BytesIO(base64.b64decode(url.split(",", 1)[1])))
    assert img.size == (96, 288)  # four 96x72 views in a 4x1 grid
    assert "target_image_id" in req.text


def test_usage_and_cost() -> None:
    with FakeOpenAIServer(scripted('{"verifiable": true}'), prompt_tokens=1000, completion_tokens=100) as server:
        answer = make_vlm(server).ask(example("query_classification"))
    assert answer.usage.prompt_tokens == 1000 and answer.usage.completion_tokens == 100
    assert answer.usage.cost_usd == pytest.approx((1000 * 2.0 + 100 * 8.0) / 1e6)
    assert not answer.usage.cached


def test_unknown_model_costs_zero_with_a_note(caplog) -> None:
    with FakeOpenAIServer(scripted('{"verifiable": true}')) as server:
        with caplog.at_level(logging.WARNING):
            answer = make_vlm(server, model="my-local-vlm").ask(example("query_classification"))
    assert answer.usage.cost_usd == 0.0
    assert "my-local-vlm" in caplog.text


@pytest.mark.parametrize(
    "first",
    [error_body(429, "slow down"), error_body(500, "boom"), error_body(503, "busy"), (502, "<html>bad gateway</html>")],
)
def test_retry_then_success(first) -> None:
    with FakeOpenAIServer(scripted(first, '{"object_id": 1}')) as server:
        answer = make_vlm(server).ask(example("box_choice"))
    assert answer.valid and answer.box_index == 1
    assert len(server.requests) == 2


def test_backoff_is_exponential_with_full_jitter(monkeypatch) -> None:
    sleeps: list[float] = []
    monkeypatch.setattr("cgb.perception.openai_vlm.time.sleep", sleeps.append)
    with FakeOpenAIServer(scripted(*[error_body(429)] * 3, '{"object_id": 0}')) as server:
        vlm = OpenAIVLM(base_url=server.base_url, cache=None, backoff_base=0.5, backoff_max=1.5, backoff_seed=7)
        vlm.ask(example("box_choice"))
    # Each delay is drawn from [0, min(cap, base * 2**attempt)]: 0.5, 1.0, 1.5 s at most.
    assert len(sleeps) == 3 and all(0 <= d <= hi for d, hi in zip(sleeps, [0.5, 1.0, 1.5], strict=True))
    assert len(set(sleeps)) == 3 and sleeps != [0.5, 1.0, 1.5]


def test_retry_after_header_is_honoured(monkeypatch) -> None:
    sleeps: list[float] = []
    monkeypatch.setattr("cgb.perception.openai_vlm.time.sleep", sleeps.append)
    limited = (*error_body(429), {"Retry-After": "2"})
    with FakeOpenAIServer(scripted(limited, limited, '{"object_id": 0}')) as server:
        vlm = OpenAIVLM(base_url=server.base_url, cache=None, backoff_base=0.0, backoff_max=1.5)
        assert vlm.ask(example("box_choice")).box_index == 0
    assert sleeps == [1.5, 1.5]  # asked for 2 s, capped by backoff_max


def test_timeout_then_success() -> None:
    calls = {"n": 0}

    def slow_first(body):
        calls["n"] += 1
        if calls["n"] == 1:
            time.sleep(1.5)
        return '{"images_same_or_not": false}'

    with FakeOpenAIServer(slow_first) as server:
        t0 = time.monotonic()
        answer = make_vlm(server, timeout=0.3).ask(example("compare"))
        elapsed = time.monotonic() - t0
    assert answer.valid and answer.same_position is False
    assert len(server.requests) == 2
    assert elapsed < 1.4  # the client gave up on the slow call


def test_retries_exhausted() -> None:
    with FakeOpenAIServer(scripted(error_body(500))) as server:
        with pytest.raises(VLMError, match="3 attempts"):
            make_vlm(server, max_retries=2).ask(example("compare"))
    assert len(server.requests) == 3


def test_connection_refused_is_retried_then_fails() -> None:
    with FakeOpenAIServer(scripted("{}")) as server:
        url = server.base_url
    vlm = OpenAIVLM(base_url=url, cache=None, backoff_base=0.0, max_retries=1, timeout=2)
    with pytest.raises(VLMError, match="connection error"):
        vlm.ask(example("compare"))


def test_401_is_a_clear_error() -> None:
    with FakeOpenAIServer(scripted(error_body(401, f"Incorrect API key provided: {SECRET}"))) as server:
        with pytest.raises(VLMError) as info:
            make_vlm(server).ask(example("compare"))
    message = str(info.value)
    assert "OPENAI_API_KEY" in message and "401" in message
    assert SECRET not in message and info.value.__cause__ is None
    assert len(server.requests) == 1  # not retried


def test_400_is_not_retried_and_scrubbed() -> None:
    with FakeOpenAIServer(scripted(error_body(400, f"bad image; key was {SECRET}"))) as server:
        with pytest.raises(VLMError, match="HTTP 400") as info:
            make_vlm(server).ask(example("compare"))
    assert SECRET not in str(info.value)
    assert len(server.requests) == 1


def test_missing_key(monkeypatch) -> None:
    monkeypatch.delenv("OPENAI_API_KEY")
    with pytest.raises(VLMError, match="OPENAI_API_KEY"):
        OpenAIVLM(cache=None).ask(example("compare"))
    # A local server (base_url) may take no key at all.
    with FakeOpenAIServer(scripted('{"images_same_or_not": true}')) as server:
        assert make_vlm(server).ask(example("compare")).same_position is True


def test_malformed_reply_is_retried_and_a_wrong_id_gets_feedback() -> None:
    """Prose is a malformed reply (sent again as is); a shown-id error is re-asked with feedback."""
    replies = scripted("Sorry, I think it is the left one.", '{"target_image_id": 99}', '{"target_image_id": 7}')
    with FakeOpenAIServer(replies) as server:
        vlm = make_vlm(server)
        answer = ask_with_feedback(vlm, example("sras_target_choice"), max_tries=3)
    assert answer.valid and answer.image_id == 7
    assert answer.usage.calls == 2 and answer.usage.prompt_tokens == 200
    assert vlm.unanswered.prompt_tokens == 100  # the prose was billed but gave no answer
    texts = [r.text for r in server.requests]
    assert texts[1] == texts[0]  # the malformed reply: the same request again
    assert "99" in texts[2] and "3, 7, 12, 45" in texts[2]


def test_replies_that_stay_malformed_are_an_error_not_an_answer() -> None:
    with FakeOpenAIServer(scripted("nope")) as server:
        with pytest.raises(VLMError, match=r"3 attempts \(last: HTTP 200 but the reply is no compare answer: "
                                           r"it was not JSON"):
            ask_with_feedback(make_vlm(server, max_retries=2), example("compare"), max_tries=3)
    assert len(server.requests) == 3


def test_well_formed_but_unusable_answers_stop_after_three_tries(tmp_path: Path) -> None:
    with FakeOpenAIServer(scripted('{"images_same_or_not": "perhaps"}')) as server:
        answer = ask_with_feedback(make_vlm(server, tmp_path), example("compare"), max_tries=3)
    assert not answer.valid and len(server.requests) == 3
    assert len(ResponseCache(tmp_path / "vlm.sqlite")) == 0  # invalid answers are never cached


def test_second_identical_call_hits_cache(tmp_path: Path) -> None:
    with FakeOpenAIServer(scripted('{"object_id": 2}')) as server:
        vlm = make_vlm(server, tmp_path)
        first = vlm.ask(example("box_choice"))
        again = make_vlm(server, tmp_path).ask(example("box_choice"))  # a fresh process would do the same
        assert len(server.requests) == 1
        assert first.box_index == again.box_index == 2
        assert vlm.total.calls == 1 and first.usage.cost_usd > 0
        assert vlm.total.cost_usd == pytest.approx(first.usage.cost_usd)
        assert again.usage.cached and again.usage.cost_usd == 0.0 and not first.usage.cached
        # Another ensemble member, detail or model is a distinct call.
        vlm.ask(replace(example("box_choice"), repeat=1))
        make_vlm(server, tmp_path, detail="low").ask(example("box_choice"))
        assert len(server.requests) == 3


def test_cached_rerun_needs_no_key_or_server(tmp_path: Path, monkeypatch) -> None:
    with FakeOpenAIServer(scripted('{"verifiable": false}')) as server:
        url = server.base_url
        make_vlm(server, tmp_path).ask(example("query_classification"))
    monkeypatch.delenv("OPENAI_API_KEY")
    answer = OpenAIVLM(base_url=url, cache=ResponseCache(tmp_path / "vlm.sqlite")).ask(example("query_classification"))
    assert answer.valid and answer.verifiable is False and answer.usage.cached


def test_pickle_drops_client() -> None:
    with FakeOpenAIServer(scripted('{"verifiable": true}')) as server:
        vlm = make_vlm(server)
        vlm.ask(example("query_classification"))
        blob = pickle.dumps(vlm)
        assert SECRET.encode() not in blob
        assert pickle.loads(blob).ask(example("query_classification")).verifiable is True


VALID_REPLIES = {
    "query_analysis": ({"target_class": "chair", "anchor_classes": ["table"], "relation": "closest to",
                        "conditions": ["wooden"]},
                       {"target_class": "chair", "anchor_classes": ["table"], "relation": "closest to",
                        "conditions": ["wooden"]}),
    "query_classification": ({"reasoning": "proximity", "verifiable": False}, {"verifiable": False}),
    "memory_retrieval_unverifiable": ({"selected_image_ids": ["00012", "00003"], "unique_question": 45},
                                      {"anchor_image_ids": [12, 3], "target_class_image_id": 45}),
    "memory_retrieval_verifiable": ({"find_or_not": True, "target_image_id": 7, "anchor_image_id": 12,
                                     "extended_description": "white lamp", "unique_question": 7},
                                    {"found": True, "target_image_id": 7, "anchor_image_id": 12,
                                     "description": "white lamp", "target_class_image_id": 7}),
    "oss_selection": ({"target_image_id": 45, "reference_image_ids": [12],
                       "extended_description_withposition": "chair on the right"},
                      {"image_id": 45, "found": True, "description": "chair on the right"}),
    "relation_parsing": ({"reasoning": "near"}, {"direction": "near"}),
    "sras_target_choice": ({"target_image_id": 3}, {"image_id": 3, "found": True}),
    "compare": ({"images_same_or_not": True}, {"same_position": True}),
    "fallback": ({"match_query_id": -1, "object_image_id": 12}, {"image_id": 12, "match": "class"}),
    "good_views": ({"reasoning_process": "ok", "image_ids": [7, 3]}, {"image_ids": [7, 3]}),
    "box_choice": ({"object_id": 2}, {"box_index": 2}),
    "size_limit": ({"large": True, "cut_off": False, "limit": True}, {"large": True, "cut_off": False}),
    "image_selection": ({"target_image_id": 12}, {"image_id": 12, "found": True}),
    "category_judge": ({"matching": ["couch"]}, {"matching": ["couch"]}),
}


@pytest.mark.parametrize("kind", KINDS)
def test_every_kind_through_the_server(kind: str) -> None:
    reply, expected = VALID_REPLIES[kind]
    with FakeOpenAIServer(scripted(json.dumps(reply))) as server:
        answer = make_vlm(server).ask(example(kind))
    assert answer.valid, answer.error
    assert isinstance(answer, type(example(kind)).answer_type)
    for name, value in expected.items():
        assert getattr(answer, name) == value, name
    assert answer.usage is not None and answer.usage.calls == 1
    assert len(server.requests) == 1


def test_key_never_leaks(tmp_path: Path, caplog) -> None:
    """Run calls including errors; the key appears in no log line, cache byte, answer or error."""
    seen: list[str] = []
    replies = scripted(
        error_body(429, f"rate limited for {SECRET}"), error_body(500), '{"object_id": 1}',
        "not json at all", '{"images_same_or_not": true}', error_body(401, f"Incorrect API key provided: {SECRET}"),
        error_body(400, f"echo {SECRET}"),
    )
    with caplog.at_level(logging.DEBUG):
        with FakeOpenAIServer(replies) as server:
            vlm = make_vlm(server, tmp_path)
            seen.append(repr(vlm.ask(example("box_choice"))))
            seen.append(repr(vlm.ask(example("compare"))))
            for kind in ("size_limit", "category_judge"):
                with pytest.raises(VLMError) as info:
                    vlm.ask(example(kind))
                seen.append(str(info.value))
                seen.append(repr(info.value.__cause__))
    assert all(r.headers.get("authorization") == f"Bearer {SECRET}" for r in server.requests)
    assert caplog.records  # retries were logged
    for record in caplog.records:
        assert SECRET not in record.getMessage()
    assert SECRET not in caplog.text
    for text in seen:
        assert SECRET not in text
    for f in tmp_path.iterdir():
        assert SECRET.encode() not in f.read_bytes()
    assert repr(vlm).count("sk-") == 0


def test_kind_markers_identify_every_prompt() -> None:
    replies = {kind: json.dumps(VALID_REPLIES[kind][0]) for kind in KINDS}
    with FakeOpenAIServer(by_kind(replies)) as server:
        vlm = make_vlm(server)
        for kind in KINDS:
            answer = vlm.ask(example(kind))
            assert answer.valid, (kind, answer.error)
        seeker = example("oss_selection")
        seeker.seek = "anchor"
        with pytest.raises(VLMError, match="anchor_image_id"):  # no anchor_image_id in the scripted reply
            make_vlm(server, max_retries=0).ask(seeker)
    assert [kind_of(r.body) for r in server.requests] == [*KINDS, "oss_selection"]


def test_broken_responder_is_a_500() -> None:
    def broken(body):
        raise RuntimeError("oops")

    with FakeOpenAIServer(broken) as server:
        with pytest.raises(VLMError, match="2 attempts"):
            make_vlm(server, max_retries=1).ask(example("compare"))
    assert len(server.errors) == 2


def test_broken_cache_does_not_stop_calls(tmp_path: Path, caplog) -> None:
    db = tmp_path / "vlm.sqlite"
    with FakeOpenAIServer(scripted('{"verifiable": true}')) as server:
        vlm = make_vlm(server, tmp_path)
        db.write_bytes(b"this is not a database" * 100)
        with caplog.at_level(logging.WARNING):
            answer = vlm.ask(example("query_classification"))
    assert answer.valid and answer.verifiable is True
    assert "response cache" in caplog.text


def test_missing_openai_package_gives_install_hint(monkeypatch) -> None:
    import sys

    monkeypatch.setitem(sys.modules, "openai", None)  # makes `import openai` fail
    with pytest.raises(VLMError, match=r"pip install -e \.\[openai\]"):
        OpenAIVLM(cache=None).ask(example("compare"))


def test_png_images_and_high_detail() -> None:
    with FakeOpenAIServer(scripted('{"object_id": 0}')) as server:
        vlm = make_vlm(server, image_format="png", max_tokens=256)
        assert vlm.name == "openai:gpt-4.1-2025-04-14/high"
        vlm.ask(example("box_choice"))
    (req,) = server.requests
    (part,) = req.image_urls
    assert part["detail"] == "high" and part["url"].startswith("data:image/png;base64,")
    img = Image.open(io.BytesIO(base64.b64decode(part["url"].split(",", 1)[1])))
    assert img.format == "PNG" and img.size == (96, 72)
    assert req.body["max_tokens"] == 256


def test_concurrent_asks_share_one_instance(tmp_path: Path) -> None:
    from concurrent.futures import ThreadPoolExecutor

    with FakeOpenAIServer(scripted('{"object_id": 1}')) as server:
        vlm = make_vlm(server, tmp_path)
        questions = [replace(example("box_choice"), repeat=i) for i in range(12)]
        with ThreadPoolExecutor(4) as pool:
            answers = list(pool.map(vlm.ask, questions))
        assert all(a.valid and a.box_index == 1 for a in answers)
        assert len(server.requests) == 12
        again = [vlm.ask(q) for q in questions]
        assert all(a.usage.cached for a in again) and len(server.requests) == 12
    assert len(ResponseCache(tmp_path / "vlm.sqlite")) == 12


def test_episodes_share_one_client_per_endpoint_key_and_timeout(monkeypatch) -> None:
    """A client per episode loaded the CA bundle and opened a TLS connection each time."""
    with FakeOpenAIServer(scripted(*['{"verifiable": true}'] * 6)) as server:
        a, b = make_vlm(server), make_vlm(server)
        for v in (a, b):
            v.ask(example("query_classification"))
        assert a._client is b._client and len(server.requests) == 2
        other_timeout = make_vlm(server, timeout=5.0)
        other_timeout.ask(example("query_classification"))
        assert other_timeout._client is not a._client
        monkeypatch.setenv("OPENAI_API_KEY", "sk-another-key")
        other_key = make_vlm(server)
        other_key.ask(example("query_classification"))
        assert other_key._client is not a._client
        assert server.requests[-1].headers["authorization"] == "Bearer sk-another-key"
