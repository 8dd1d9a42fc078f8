"""Recover a JSON object from a chat model's output.

Models wrap JSON in code fences or prose, use single quotes, trailing commas,
Python literals (True/False/None), ``//`` comments copied from the prompt, bare
words, and get cut off by token limits. ``parse_json_object`` tries strict JSON
first, then a forgiving recursive-descent parser. On truncation it keeps what
is complete: finished key/value pairs and finished list items; a string,
number or word that runs into the end of the text is dropped because it may be
cut short.
"""

from __future__ import annotations

import json
import re
from typing import Any

_FENCE = re.compile(r"```[ \t]*(?:json|JSON|javascript|js)?[ \t]*\n?(.*?)(?:```|\Z)", re.S)
_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
_WORD_END = set(",}]:\n\r")
_LITERALS = {
    "true": True, "false": False, "null": None, "none": None,
    "nan": None, "undefined": None,
}


class JSONRecoveryError(ValueError):
    """No JSON object could be recovered from the text."""


class _EOF(Exception):
    """The text ended inside a value."""


class _Parser:
    def __init__(self, text: str, pos: int) -> None:
        self.s = text
        self.i = pos
        self.truncated = False

    def error(self, what: str) -> ValueError:
        return ValueError(f"{what} at character {self.i}")

    def skip(self) -> None:
        """Skip whitespace and comments (// ..., # ..., /* ... */)."""
        s, n = self.s, len(self.s)
        while self.i < n:
            c = s[self.i]
            if c.isspace():
                self.i += 1
            elif s.startswith("//", self.i) or c == "#":
                j = s.find("\n", self.i)
                self.i = n if j < 0 else j + 1
            elif s.startswith("/*", self.i):
                j = s.find("*/", self.i + 2)
                self.i = n if j < 0 else j + 2
            else:
                break

    def eof(self) -> bool:
        self.skip()
        return self.i >= len(self.s)

    def value(self) -> Any:
        if self.eof():
            raise _EOF
        c = self.s[self.i]
        if c == "{":
            return self.obj()
        if c == "[":
            return self.arr()
        if c in "\"'":
            return self.string()
        m = _NUMBER.match(self.s, self.i)
        if m and not (m.end() < len(self.s) and (self.s[m.end()].isalpha() or self.s[m.end()] == "_")):
            self.i = m.end()
            if self.i >= len(self.s):
                raise _EOF  # the number may be cut short
            text = m.group(0)
            try:
                num = float(text)
            except ValueError as exc:
                raise self.error(f"bad number {text!r}") from exc
            return int(num) if re.fullmatch(r"[-+]?\d+", text) else num
        return self.word()

    def word(self) -> Any:
        """A bare word up to a delimiter: a literal (true, None, ...) or an unquoted string."""
        s, n, j = self.s, len(self.s), self.i
        while j < n and s[j] not in _WORD_END:
            j += 1
        if j >= n:
            self.i = n
            raise _EOF
        text = s[self.i:j].strip()
        if not text:
            raise self.error(f"unexpected {s[self.i]!r}")
        self.i = j
        low = text.lower()
        return _LITERALS[low] if low in _LITERALS else text

    def string(self) -> str:
        s, n = self.s, len(self.s)
        quote = s[self.i]
        j = self.i + 1
        while j < n:
            c = s[j]
            if c == "\\":
                j += 2
                continue
            if c == quote:
                break
            j += 1
        if j >= n:
            self.i = n
            raise _EOF
        body = s[self.i + 1:j]
        self.i = j + 1
        if quote == "'":
            body = body.replace("\\'", "'")
            body = re.sub(r'(?<!\\)"', '\\"', body)
        try:
            return json.loads(f'"{body}"', strict=False)
        except json.JSONDecodeError:
            return body

    def key(self) -> str:
        if self.s[self.i] in "\"'":
            return self.string()
        s, n, j = self.s, len(self.s), self.i
        while j < n and s[j] not in ":,}\n":
            j += 1
        if j >= n:
            self.i = n
            raise _EOF
        k = s[self.i:j].strip()
        if not k or s[j] != ":":
            raise self.error("expected a key")
        self.i = j
        return k

    def obj(self) -> dict[str, Any]:
        self.i += 1
        out: dict[str, Any] = {}
        while True:
            if self.eof():
                self.truncated = True
                return out
            c = self.s[self.i]
            if c == "}":
                self.i += 1
                return out
            if c == ",":
                self.i += 1
                continue
            try:
                k = self.key()
                if self.eof():
                    raise _EOF
                if self.s[self.i] not in ":=":
                    raise self.error("expected ':'")
                self.i += 1
                v = self.value()
            except _EOF:
                self.truncated = True
                return out
            out[k] = v

    def arr(self) -> list[Any]:
        self.i += 1
        out: list[Any] = []
        while True:
            if self.eof():
                self.truncated = True
                return out
            c = self.s[self.i]
            if c == "]":
                self.i += 1
                return out
            if c == ",":
                self.i += 1
                continue
            if c == "}":
                raise self.error("'}' inside a list")
            try:
                v = self.value()
            except _EOF:
                self.truncated = True
                return out
            out.append(v)


def _candidates(text: str) -> list[str]:
    """Texts to try, best first: fenced blocks, then the whole text."""
    blocks = [m.group(1) for m in _FENCE.finditer(text) if "{" in m.group(1)]
    return [*blocks, text]


def parse_json_object(text: str) -> tuple[dict[str, Any], bool]:
    """(object, truncated) recovered from ``text``; raises ``JSONRecoveryError`` if there is none."""
    if text is None or not str(text).strip():
        raise JSONRecoveryError("the output was empty")
    text = str(text)
    last_error = "no '{' found"
    for cand in _candidates(text):
        stripped = cand.strip()
        try:
            data = json.loads(stripped)
        except (json.JSONDecodeError, ValueError):
            data = None
        if isinstance(data, dict):
            return data, False
        if isinstance(data, list) and data and isinstance(data[0], dict):
            return data[0], False
        start = cand.find("{")
        while start >= 0:
            parser = _Parser(cand, start)
            try:
                obj = parser.obj()
            except ValueError as exc:
                last_error = str(exc)
                start = cand.find("{", start + 1)
                continue
            if obj or not parser.truncated:
                return obj, parser.truncated
            last_error = "the output ended before any complete field"
            break
    raise JSONRecoveryError(f"no JSON object could be read ({last_error})")
