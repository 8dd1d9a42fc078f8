"""JSON schemas of the typed answers, for chat servers that constrain their output to one.

Each question kind's prompt asks for a fixed set of JSON fields, each shown with
an example value (``cgb.perception.prompts.ANSWER_FIELDS``); the schema of its
answer is built from them: one property per field, typed by its example
(string, boolean, integer, array of strings or integers), the relation word an
enum of ``DIRECTIONS``, every field required and no other allowed, which is
what OpenAI's ``strict`` structured outputs and vLLM's guided decoding accept.
Fields keep the prompt's order, so a model writes its reasoning before the
answer it reasons about.

``response_format(question, mode)`` is the request's ``response_format`` for a
mode of ``MODES``: ``json_schema`` (the schema above), ``json_object`` (any JSON
object) or ``none`` (no constraint; the prompt still asks for JSON).
"""

from __future__ import annotations

import json
from typing import Any

from cgb.perception import questions as q
from cgb.perception.prompts import answer_fields

MODES = ("json_schema", "json_object", "none")
"""Response formats, most constrained first (a server that refuses one gets the next)."""

_TYPES = {str: "string", bool: "boolean", int: "integer", float: "number"}


def _property(name: str, example: str, kind: str) -> dict[str, Any]:
    if kind == q.RelationParsing.kind and name == "reasoning":
        return {"type": "string", "enum": list(q.DIRECTIONS)}
    value = json.loads(example)
    if isinstance(value, list):
        item = _TYPES[type(value[0])] if value else "string"
        return {"type": "array", "items": {"type": item}}
    return {"type": _TYPES[type(value)]}


def schema_name(question: q.Question) -> str:
    """``cgb_<kind>`` (``cgb_oss_selection_anchor`` for an anchor-seeking OSS selection)."""
    seek = "_anchor" if isinstance(question, q.OSSSelection) and question.seek == "anchor" else ""
    return f"cgb_{question.kind}{seek}"


def answer_schema(question: q.Question) -> dict[str, Any]:
    """The JSON schema of the object the prompt of ``question`` asks for."""
    fields = answer_fields(question)
    return {
        "type": "object",
        "properties": {name: _property(name, example, question.kind) for name, example in fields},
        "required": [name for name, _ in fields],
        "additionalProperties": False,
    }


def response_format(question: q.Question, mode: str) -> dict[str, Any] | None:
    """The ``response_format`` of a chat-completions request in ``mode`` (None for ``none``)."""
    if mode == "json_schema":
        return {"type": "json_schema",
                "json_schema": {"name": schema_name(question), "schema": answer_schema(question), "strict": True}}
    if mode == "json_object":
        return {"type": "json_object"}
    if mode == "none":
        return None
    raise ValueError(f"response format must be one of {', '.join(MODES)}, got {mode!r}")


def refuses_format(status: int, message: str, mode: str) -> bool:
    """Whether an HTTP error says the server does not take ``mode`` as a response format.

    OpenAI (a model without structured outputs), vLLM, llama.cpp and LM Studio answer a
    format they do not support with a 400 (or 422) naming ``response_format`` or the format.
    """
    if mode == "none" or status not in (400, 422):
        return False
    text = message.lower()
    return any(word in text for word in ("response_format", "response format", mode, "structured output"))
