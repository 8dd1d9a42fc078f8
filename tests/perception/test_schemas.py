"""JSON-schema structured output: a schema per answer type, and the fallback for servers that refuse it."""

from __future__ import annotations

import json
import logging

import pytest

from cgb.perception.openai_vlm import OpenAIVLM
from cgb.perception.parsing import parse_reply
from cgb.perception.prompts import answer_fields, render_prompt
from cgb.perception.schemas import (
    MODES,
    answer_schema,
    refuses_format,
    response_format,
    schema_name,
)
from tests.perception.fake_openai import FakeOpenAIServer, error_body, scripted, without_json_schema
from tests.perception.question_samples import KINDS, example

SECRET = "sk-test-SCHEMA-0123456789abcdef"


@pytest.fixture(autouse=True)
def _key(monkeypatch) -> None:
    monkeypatch.setenv("OPENAI_API_KEY", SECRET)
    import cgb.perception.openai_vlm as ov

    monkeypatch.setattr(ov, "_FORMATS", {})  # what earlier tests' servers refused is theirs


def conforms(schema: dict, value) -> bool:
    """The subset of JSON Schema the answer schemas use (object, array, enum, scalar types)."""
    t = schema["type"]
    if "enum" in schema and value not in schema["enum"]:
        return False
    if t == "object":
        return (isinstance(value, dict) and set(value) == set(schema["required"]) == set(schema["properties"])
                and all(conforms(schema["properties"][k], v) for k, v in value.items()))
    if t == "array":
        return isinstance(value, list) and all(conforms(schema["items"], v) for v in value)
    types = {"string": str, "boolean": bool, "integer": int, "number": (int, float)}
    return isinstance(value, types[t]) and not (t == "integer" and isinstance(value, bool))


def example_object(question) -> dict:
    obj = {name: json.loads(ex) for name, ex in answer_fields(question)}
    if question.kind == "relation_parsing":
        obj["reasoning"] = "near"
    return obj


@pytest.mark.parametrize("kind", [*KINDS, "oss_selection:anchor"])
def test_every_answer_schema_is_strict_and_fits_its_prompt(kind: str) -> None:
    question = example(kind.split(":")[0])
    if kind.endswith(":anchor"):
        question.seek = "anchor"
    schema = answer_schema(question)
    # OpenAI's strict mode: every property required, no others, in the prompt's order.
    assert schema["type"] == "object" and schema["additionalProperties"] is False
    assert schema["required"] == list(schema["properties"]) == [n for n, _ in answer_fields(question)]
    fmt = response_format(question, "json_schema")
    assert fmt == {"type": "json_schema", "json_schema": {"name": schema_name(question), "schema": schema,
                                                           "strict": True}}
    assert len(schema_name(question)) <= 64 and schema_name(question).replace("_", "").isalnum()
    # The prompt's own example fits the schema, and every field the prompt names is in the text.
    obj = example_object(question)
    assert conforms(schema, obj), obj
    text = render_prompt(question).text
    assert all(f'"{name}"' in text for name in schema["properties"])
    # An object of the schema's shape is never a malformed reply (at worst its ids are not shown).
    assert parse_reply(question, json.dumps(obj))[1] is None


def test_schema_types() -> None:
    props = answer_schema(example("memory_retrieval_verifiable"))["properties"]
    assert props["find_or_not"] == {"type": "boolean"} and props["target_image_id"] == {"type": "integer"}
    assert props["extended_description"] == {"type": "string"}
    assert answer_schema(example("good_views"))["properties"]["image_ids"] == {"type": "array",
                                                                             "items": {"type": "integer"}}
    assert answer_schema(example("relation_parsing"))["properties"]["reasoning"]["enum"] == [
        "up", "down", "near", "far", "between"]
    assert response_format(example("compare"), "json_object") == {"type": "json_object"}
    assert response_format(example("compare"), "none") is None
    with pytest.raises(ValueError, match="json_schema, json_object, none"):
        response_format(example("compare"), "yaml")


def test_refusal_detection() -> None:
    assert refuses_format(400, "Invalid parameter: 'response_format' of type 'json_schema' is not supported "
                               "with this model.", "json_schema")
    assert refuses_format(400, 'response_format type must be one of "text" or "json_object"', "json_schema")
    assert not refuses_format(400, "image too large", "json_schema")
    assert not refuses_format(500, "response_format broke us", "json_schema")
    assert not refuses_format(400, "response_format", "none")


def test_a_server_taking_json_schema_gets_it_for_every_question() -> None:
    with FakeOpenAIServer(scripted('{"reasoning": "x", "object_id": 1}')) as server:
        vlm = OpenAIVLM(base_url=server.base_url, cache=None, backoff_base=0)
        for _ in range(3):
            assert vlm.ask(example("box_choice")).box_index == 1
    assert [r.body["response_format"]["type"] for r in server.requests] == ["json_schema"] * 3
    sent = server.requests[0].body["response_format"]["json_schema"]
    assert sent["name"] == "cgb_box_choice" and sent["schema"] == answer_schema(example("box_choice"))
    assert vlm.response_formats == {"json_schema": 3} and vlm.format_note is None


def test_a_server_refusing_json_schema_falls_back_once_and_it_is_recorded(caplog) -> None:
    with caplog.at_level(logging.WARNING), \
            FakeOpenAIServer(without_json_schema(scripted('{"object_id": 1}'))) as server:
        first = OpenAIVLM(base_url=server.base_url, cache=None, backoff_base=0, max_retries=0)
        assert first.ask(example("box_choice")).box_index == 1  # the refusal is not a failed attempt
        later = OpenAIVLM(base_url=server.base_url, cache=None, backoff_base=0)  # another episode
        for _ in range(3):
            assert later.ask(example("box_choice")).box_index == 1
    kinds = [(r.body.get("response_format") or {}).get("type") for r in server.requests]
    assert kinds == ["json_schema", "json_object", "json_object", "json_object", "json_object"]
    assert first.response_formats == {"json_object": 1} and "refused response_format json_schema" in first.format_note
    assert later.response_formats == {"json_object": 3}
    assert caplog.text.count("refused response_format json_schema") == 1


def test_a_server_refusing_both_formats_gets_none() -> None:
    with FakeOpenAIServer(without_json_schema(scripted('{"object_id": 2}'), also_json_object=True)) as server:
        vlm = OpenAIVLM(base_url=server.base_url, cache=None, backoff_base=0)
        assert vlm.ask(example("box_choice")).box_index == 2
        assert vlm.ask(example("box_choice")).box_index == 2
    kinds = [(r.body.get("response_format") or {}).get("type") for r in server.requests]
    assert kinds == ["json_schema", "json_object", None, None]
    assert vlm.response_formats == {"none": 2}


def test_other_400s_are_not_taken_for_a_refused_format() -> None:
    from cgb.perception.questions import VLMError

    with FakeOpenAIServer(scripted(error_body(400, "image could not be decoded"))) as server:
        with pytest.raises(VLMError, match="HTTP 400"):
            OpenAIVLM(base_url=server.base_url, cache=None, backoff_base=0).ask(example("box_choice"))
    assert len(server.requests) == 1


def test_modes_and_json_mode() -> None:
    assert MODES == ("json_schema", "json_object", "none")
    assert OpenAIVLM(cache=None, json_mode=False).response_format == "none"
    assert OpenAIVLM(cache=None, response_format="json_object").response_format == "json_object"
    with pytest.raises(ValueError, match="response_format"):
        OpenAIVLM(cache=None, response_format="xml")


def test_rows_record_the_response_format_and_the_fallback(tmp_path) -> None:
    from cgb.run.runner import RunConfig, run
    from cgb.run.store import ResultStore
    from tests.perception.fake_openai import by_kind
    from tests.run.benchfix import SIZE, make_bench

    replies = {"query_classification": '{"verifiable": false}', "relation_parsing": '{"reasoning": "near"}'}
    with FakeOpenAIServer(without_json_schema(by_kind(replies))) as server:
        cfg = RunConfig(bench=make_bench(tmp_path / "bench"), out=tmp_path / "run",
                        method="tests.run.benchfix:AskTwice", render_size=SIZE, workers=0,
                        perception={"base_url": server.base_url, "cache": None},
                        perception_factory="tests.run.benchfix:openai_perception")
        o = run(cfg, progress=False)
    assert (o.done, o.failed) == (6, 0)
    assert len(server.requests) == 13  # one refused request in this process, then 12 answered
    rows = ResultStore(tmp_path / "run" / "results.sqlite").rows()
    assert all(r["trace"]["vlm"]["response_formats"] == {"json_object": 2} for r in rows)
    notes = [r["trace"]["vlm"].get("format_note") for r in rows]
    assert sum(n is not None for n in notes) == 1 and "refused response_format json_schema" in next(filter(None, notes))
