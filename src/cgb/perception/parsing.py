"""Parse a chat model's text into the typed answer of a question (pure functions).

``parse_answer(question, text)`` never raises on bad model output: it returns
an answer of ``question.answer_type`` with ``raw`` set, and when the output is
unusable (no JSON, a missing field, an id that was not shown) ``valid=False``
and ``error`` holds feedback for a re-ask (``ask_with_feedback``). Field names
follow the prompts (``cgb.perception.prompts``), with a few aliases models
tend to use. Ids may come as 12, "12", "00012", "image 12" or "12.color";
-1, null and "none" mean "no image".
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterable
from typing import Any

from cgb.perception import questions as q
from cgb.perception.lenient_json import JSONRecoveryError, parse_json_object

_INT = re.compile(r"[-+]?\d+")
_NONE_WORDS = {"", "none", "null", "nil", "n/a", "na", "no", "not found", "nothing", "-"}


class _Invalid(Exception):
    """The output parsed as JSON but cannot be used; the message says why."""


class _Missing(_Invalid):
    """The JSON object lacks the fields of the question's answer (a reply of another shape)."""


# --- field helpers -------------------------------------------------------------


def _norm_key(key: str) -> str:
    return re.sub(r"[\s\-]+", "_", str(key).strip().lower())


def _field(data: dict[str, Any], *names: str) -> tuple[bool, Any]:
    """(present, value) of the first of ``names`` in ``data`` (keys compared case- and separator-blind)."""
    norm = {_norm_key(k): v for k, v in data.items()}
    for name in names:
        if name in norm:
            return True, norm[name]
    return False, None


def to_bool(value: Any, name: str) -> bool:
    """A boolean from true/false, "yes"/"no", 1/0; anything else is invalid."""
    if isinstance(value, bool):
        return value
    if isinstance(value, (int, float)) and value in (0, 1):
        return bool(value)
    if isinstance(value, str):
        low = value.strip().lower().rstrip(".")
        if low in {"true", "yes", "y", "1", "same"}:
            return True
        if low in {"false", "no", "n", "0", "different", "not same"}:
            return False
    raise _Invalid(f'"{name}" must be true or false, got {value!r}')


def to_id(value: Any, name: str) -> int | None:
    """An image/object id from an int or a string containing one; None for "no id" (-1, null, "none")."""
    if value is None:
        return None
    if isinstance(value, bool):
        raise _Invalid(f'"{name}" must be an id number, got {value!r}')
    if isinstance(value, (list, tuple)):
        if len(value) == 1:
            return to_id(value[0], name)
        raise _Invalid(f'"{name}" must be a single id, got {value!r}')
    if isinstance(value, float):
        if math.isnan(value):
            return None
        if value != int(value):
            raise _Invalid(f'"{name}" must be a whole number, got {value!r}')
        value = int(value)
    if isinstance(value, int):
        return None if value < 0 else value
    text = str(value).strip()
    if text.lower() in _NONE_WORDS:
        return None
    m = _INT.search(text)
    if not m:
        raise _Invalid(f'"{name}" must be an id number, got {value!r}')
    num = int(m.group(0))
    return None if num < 0 else num


def to_ids(value: Any, name: str) -> list[int]:
    """A list of ids (duplicates and "no id" entries dropped, order kept)."""
    if value is None:
        return []
    if isinstance(value, str):
        items: Iterable[Any] = _INT.findall(value)
    elif isinstance(value, (list, tuple)):
        items = value
    else:
        items = [value]
    out: list[int] = []
    for item in items:
        i = to_id(item, name)
        if i is not None and i not in out:
            out.append(i)
    return out


def to_text(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, (list, tuple)):
        return "; ".join(to_text(v) for v in value)
    return str(value).strip()


def to_texts(value: Any) -> list[str]:
    if value is None:
        return []
    if isinstance(value, (list, tuple)):
        return [t for t in (to_text(v) for v in value) if t]
    text = to_text(value)
    return [text] if text and text.lower() not in _NONE_WORDS else []


def _require(data: dict[str, Any], *names: str) -> Any:
    present, value = _field(data, *names)
    if not present:
        raise _Missing(f'the field "{names[0]}" is missing')
    return value


def _check(ids: Iterable[int | None], valid: Iterable[int], name: str, what: str = "image") -> None:
    allowed = set(valid)
    bad = [i for i in ids if i is not None and i not in allowed]
    if bad:
        raise _Invalid(f'"{name}" has {what} id {bad[0]}, which was not shown')


def valid_ids_text(ids: Iterable[int]) -> str:
    """'0, 1, 2' (long lists kept whole: the model needs every id)."""
    return ", ".join(str(i) for i in ids)


# --- per-kind parsers: (question, data) -> answer fields --------------------------


def _query_analysis(question: q.QueryAnalysis, d: dict[str, Any]) -> dict[str, Any]:
    target = to_text(_require(d, "target_class", "target", "target_object"))
    if not target or target.lower() in _NONE_WORDS:
        raise _Invalid('"target_class" must name the target object class')
    _, anchors = _field(d, "anchor_classes", "anchor_class", "anchors", "anchor")
    _, relation = _field(d, "relation", "spatial_relation", "relationship")
    _, conditions = _field(d, "conditions", "condition", "attributes")
    return {
        "target_class": target,
        "anchor_classes": to_texts(anchors),
        "relation": to_text(relation),
        "conditions": to_texts(conditions),
    }


def _classification(question: q.QueryClassification, d: dict[str, Any]) -> dict[str, Any]:
    present, value = _field(d, "verifiable", "is_verifiable")
    if present:
        return {"verifiable": to_bool(value, "verifiable")}
    present, value = _field(d, "query_type", "type", "category", "classification")
    if present and isinstance(value, str):
        low = value.lower()
        if "unverifiable" in low or "not verifiable" in low:
            return {"verifiable": False}
        if "verifiable" in low:
            return {"verifiable": True}
    raise _Missing('the field "verifiable" is missing')


def _unverifiable(question: q.UnverifiableRetrieval, d: dict[str, Any]) -> dict[str, Any]:
    ids = to_ids(_require(d, "selected_image_ids", "image_ids", "anchor_image_ids"), "selected_image_ids")
    _, unique = _field(d, "unique_question", "target_class_image_id")
    target = to_id(unique, "unique_question")
    _check(ids, question.image_ids, "selected_image_ids")
    _check([target], question.image_ids, "unique_question")
    return {"anchor_image_ids": ids[:3], "target_class_image_id": target}


def _verifiable(question: q.VerifiableRetrieval, d: dict[str, Any]) -> dict[str, Any]:
    has_found, found = _field(d, "find_or_not", "found")
    has_target, target = _field(d, "target_image_id")
    if not has_found and not has_target:
        raise _Missing('the fields "find_or_not" and "target_image_id" are missing')
    target_id = to_id(target, "target_image_id")
    anchor_id = to_id(_field(d, "anchor_image_id")[1], "anchor_image_id")
    unique = to_id(_field(d, "unique_question", "target_class_image_id")[1], "unique_question")
    for name, value in (("target_image_id", target_id), ("anchor_image_id", anchor_id), ("unique_question", unique)):
        _check([value], question.image_ids, name)
    is_found = to_bool(found, "find_or_not") if has_found else target_id is not None
    return {
        "found": bool(is_found and target_id is not None),
        "target_image_id": target_id,
        "anchor_image_id": anchor_id,
        "description": to_text(_field(d, "extended_description", "description")[1]),
        "target_class_image_id": unique,
    }


def _image_choice(field_names: tuple[str, ...]) -> Callable[[q.ImageQuestion, dict[str, Any]], dict[str, Any]]:
    def parse(question: q.ImageQuestion, d: dict[str, Any]) -> dict[str, Any]:
        image_id = to_id(_require(d, *field_names), field_names[0])
        _check([image_id], question.image_ids, field_names[0])
        _, with_pos = _field(d, "extended_description_withposition", "extended_description_with_position")
        _, plain = _field(d, "extended_description", "description")
        return {
            "image_id": image_id,
            "found": image_id is not None,
            "reason": to_text(_field(d, "reasoning", "reasoning_process", "reason")[1]),
            "description": to_text(with_pos) or to_text(plain),
        }

    return parse


_target_choice = _image_choice(("target_image_id", "image_id", "selected_image_id"))
_anchor_choice = _image_choice(("anchor_image_id", "image_id"))


def _oss(question: q.OSSSelection, d: dict[str, Any]) -> dict[str, Any]:
    return (_anchor_choice if question.seek == "anchor" else _target_choice)(question, d)


_DIRECTION_WORDS: tuple[tuple[str, str], ...] = (
    ("between", "between"), ("up", "up"), ("down", "down"), ("near", "near"), ("far", "far"),
    ("above", "up"), ("on top", "up"), ("over", "up"), ("lying on", "up"), ("supported", "up"),
    ("below", "down"), ("under", "down"), ("beneath", "down"), ("supporting", "down"),
    ("closest", "near"), ("nearest", "near"), ("close", "near"), ("next to", "near"),
    ("farthest", "far"), ("furthest", "far"),
)


def _direction(value: Any) -> str | None:
    text = to_text(value).lower().strip().strip(".\"'")
    if text in q.DIRECTIONS:
        return text
    # The earliest direction word in the text wins ("down: the target is below ...").
    hits = []
    for word, direction in _DIRECTION_WORDS:
        m = re.search(rf"\b{re.escape(word)}\b", text)
        if m:
            hits.append((m.start(), direction))
    return min(hits)[1] if hits else None


def _relation(question: q.RelationParsing, d: dict[str, Any]) -> dict[str, Any]:
    names = ("relation", "direction", "spatial_relation", "reasoning")
    for name in names:
        present, value = _field(d, name)
        if present and (direction := _direction(value)) is not None:
            return {"direction": direction}
    if not any(_field(d, name)[0] for name in names):
        raise _Missing('the field "reasoning" is missing')
    raise _Invalid('"reasoning" must be one of up, down, near, far, between')


def _compare(question: q.Compare, d: dict[str, Any]) -> dict[str, Any]:
    value = _require(d, "images_same_or_not", "same_position", "same")
    return {"same_position": to_bool(value, "images_same_or_not")}


def _fallback(question: q.FallbackChoice, d: dict[str, Any]) -> dict[str, Any]:
    has_q, query_id = _field(d, "match_query_id")
    has_o, object_id = _field(d, "object_image_id")
    if not has_q and not has_o:
        raise _Missing('the fields "match_query_id" and "object_image_id" are missing')
    qid, oid = to_id(query_id, "match_query_id"), to_id(object_id, "object_image_id")
    _check([qid], question.image_ids, "match_query_id")
    _check([oid], question.image_ids, "object_image_id")
    if qid is not None:
        return {"image_id": qid, "match": "query"}
    if oid is not None:
        return {"image_id": oid, "match": "class"}
    return {"image_id": None, "match": "none"}


def _good_views(question: q.GoodViews, d: dict[str, Any]) -> dict[str, Any]:
    ids = to_ids(_require(d, "image_ids", "selected_image_ids"), "image_ids")
    _check(ids, question.image_ids, "image_ids")
    return {"image_ids": ids[: question.max_views]}


def _box_choice(question: q.BoxChoice, d: dict[str, Any]) -> dict[str, Any]:
    index = to_id(_require(d, "object_id", "box_id", "id"), "object_id")
    _check([index], range(len(question.detections)), "object_id", what="object")
    return {"box_index": index}


def _size_limit(question: q.SizeLimit, d: dict[str, Any]) -> dict[str, Any]:
    has_l, limit = _field(d, "limit")
    has_g, large = _field(d, "large", "is_large")
    has_c, cut = _field(d, "cut_off", "cut", "incomplete", "truncated")
    if not (has_l or has_g or has_c):
        raise _Missing('the field "limit" is missing')
    large_b = to_bool(large, "large") if has_g else False
    cut_b = to_bool(cut, "cut_off") if has_c else False
    # A bare "limit" (the paper's only field) says "do not trust this view's extent".
    if has_l and not (has_g or has_c):
        cut_b = to_bool(limit, "limit")
    return {"large": large_b, "cut_off": cut_b}


def _category(question: q.CategoryJudge, d: dict[str, Any]) -> dict[str, Any]:
    value = _require(d, "matching", "matching_candidates", "matches", "labels", "selected")
    by_name = {c.strip().lower(): c for c in question.candidates}
    items = value if isinstance(value, (list, tuple)) else to_texts(value)
    out: list[str] = []
    for item in items:
        if isinstance(item, int) and not isinstance(item, bool) and 0 <= item < len(question.candidates):
            name = question.candidates[item]
        else:
            name = by_name.get(to_text(item).lower())
            if name is None:
                raise _Invalid(f'"matching" has {to_text(item)!r}, which is not a candidate')
        if name not in out:
            out.append(name)
    return {"matching": out}


PARSERS: dict[str, Callable[[Any, dict[str, Any]], dict[str, Any]]] = {
    q.QueryAnalysis.kind: _query_analysis,
    q.QueryClassification.kind: _classification,
    q.UnverifiableRetrieval.kind: _unverifiable,
    q.VerifiableRetrieval.kind: _verifiable,
    q.OSSSelection.kind: _oss,
    q.RelationParsing.kind: _relation,
    q.SRASTargetChoice.kind: _target_choice,
    q.Compare.kind: _compare,
    q.FallbackChoice.kind: _fallback,
    q.GoodViews.kind: _good_views,
    q.BoxChoice.kind: _box_choice,
    q.SizeLimit.kind: _size_limit,
    q.ImageSelection.kind: _target_choice,
    q.CategoryJudge.kind: _category,
}


def feedback(question: q.Question, problem: str) -> str:
    """Feedback text for a re-ask: what was wrong and, for image questions, the ids that exist."""
    text = f"Your previous answer could not be used: {problem}."
    if isinstance(question, q.ImageQuestion):
        text += f" The only valid image ids are: {valid_ids_text(question.image_ids)} (or -1 for none)."
    elif isinstance(question, q.BoxChoice):
        text += f" The only valid object ids are 0 to {len(question.detections) - 1}."
    elif isinstance(question, q.CategoryJudge):
        text += " Choose only among: " + ", ".join(repr(c) for c in question.candidates) + "."
    return text + " Reply with a single JSON object with the requested fields."


def parse_answer(question: q.Question, text: str) -> q.Answer:
    """The typed answer to ``question`` read from the model's ``text`` (``raw`` = text)."""
    return parse_reply(question, text)[0]


def parse_reply(question: q.Question, text: str, *, max_chars: int | None = None) -> tuple[q.Answer, str | None]:
    """(the typed answer, why the reply is malformed or None).

    A reply is *malformed* when it does not parse into the question's answer type at all:
    no JSON object can be read from it (prose, truncated past recovery, junk), the object
    has not the answer's fields, or it is longer than ``max_chars``. Its answer is invalid,
    like that of a well-formed reply whose values cannot be used (an id that was not
    shown), but a chat backend retries a malformed reply as a transport fault instead of
    asking again with feedback (``cgb.perception.openai_vlm``).
    """
    answer_type = type(question).answer_type
    parser = PARSERS.get(question.kind)
    if parser is None:
        raise TypeError(f"parse_answer: no parser for question kind {question.kind!r}")
    raw = "" if text is None else str(text)
    if max_chars is not None and len(raw) > max_chars:
        why = f"the reply is {len(raw)} characters long, more than the {max_chars} an answer may take"
        return answer_type(valid=False, error=feedback(question, why), raw=raw[:max_chars]), why
    try:
        data, _truncated = parse_json_object(raw)
        try:
            fields = parser(question, data)
        except _Invalid:
            # Some models wrap the answer: {"answer": {...}}; read the single inner object.
            inner = [v for v in data.values() if isinstance(v, dict)]
            if len(data) != 1 or len(inner) != 1:
                raise
            fields = parser(question, inner[0])
    except JSONRecoveryError as exc:
        why = f"it was not JSON ({exc})"
        return answer_type(valid=False, error=feedback(question, why), raw=raw), why
    except _Missing as exc:
        return answer_type(valid=False, error=feedback(question, str(exc)), raw=raw), str(exc)
    except _Invalid as exc:
        return answer_type(valid=False, error=feedback(question, str(exc)), raw=raw), None
    return answer_type(raw=raw, **fields), None
