"""A real local chat-completions server for tests: scripted answers, recorded requests.

Usage::

    from tests.perception.fake_openai import FakeOpenAIServer, scripted

    with FakeOpenAIServer(scripted('{"object_id": 1}')) as server:
        vlm = OpenAIVLM(base_url=server.base_url, cache=None, backoff_base=0)
        answer = vlm.ask(question)
        assert server.requests[0].body["model"] == "gpt-4.1-2025-04-14"

A responder is called with the request's JSON body and returns either the
assistant's text (wrapped into a chat.completion with token usage), or
``(status, body)`` / ``(status, body, headers)`` for any HTTP reply (``body``
a dict is sent as JSON, a str as is). It may sleep to simulate a slow server.
The server listens on 127.0.0.1 at a random port, in a daemon thread.

Faults (``fault(mode, ...)``, a reply like any other) inject what a real
server or proxy does wrong: ``"5xx"`` (HTTP 503), ``"429"`` (with Retry-After),
``"reset"`` (connection closed without a reply), ``"invalid_json"`` (a JSON
content type over a broken body), ``"html"`` (an HTML page with status 200),
``"empty_choices"`` (a completion without choices, tokens billed), ``"hang"``
(no reply for ``seconds``), ``"trickle"`` (a valid reply sent one byte every
``interval`` seconds) and ``"echo_key"`` (a 400 whose message repeats the
Authorization header, as some proxies do).

``without_json_schema(responder)`` is a server that refuses the JSON-schema response
format (a 400 naming ``response_format``), as servers without structured outputs do.

For end-to-end tests of a method, ``by_kind({"box_choice": '{"object_id": 1}',
"fallback": lambda body: ...})`` answers each question kind with its own script
(``kind_of(body)`` tells which kind a request asks); a responder that raises
is answered with HTTP 500 and recorded in ``server.errors``.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any


@dataclass(frozen=True)
class Fault:
    """A misbehaving reply (see ``fault``)."""

    mode: str
    seconds: float = 0.0
    """hang: how long; trickle: seconds between bytes."""
    text: str = "{}"
    """trickle: the assistant text of the reply sent slowly."""


Reply = str | Fault | tuple[int, Any] | tuple[int, Any, dict[str, str]]
Responder = Callable[[dict[str, Any]], Reply]

FAULT_MODES = ("5xx", "429", "reset", "invalid_json", "html", "empty_choices", "hang", "trickle", "echo_key")


def fault(mode: str, *, seconds: float = 30.0, retry_after: float = 1.0, text: str = "{}") -> Reply:
    """A reply that injects one of ``FAULT_MODES``."""
    if mode == "5xx":
        return error_body(503, "server overloaded")
    if mode == "429":
        return (*error_body(429, "rate limited"), {"Retry-After": f"{retry_after:g}"})
    if mode == "invalid_json":
        return 200, '{"id": "chatcmpl-x", "choices": [{"message": '
    if mode == "html":
        return 200, "<html><body>502 Bad Gateway (proxy)</body></html>", {"Content-Type": "text/html"}
    if mode == "empty_choices":
        body = completion("")
        body["choices"] = []
        return 200, body
    if mode in ("reset", "hang", "trickle", "echo_key"):
        return Fault(mode, seconds, text)
    raise ValueError(f"unknown fault {mode!r}; modes: {FAULT_MODES}")


@dataclass
class Request:
    """One request the server received."""

    path: str
    headers: dict[str, str]
    """HTTP headers, names lower-cased (``headers["authorization"]``)."""
    body: dict[str, Any]
    time: float = field(default_factory=time.monotonic)

    @property
    def user_content(self) -> list[dict[str, Any]]:
        """The content parts of the last user message."""
        users = [m for m in self.body.get("messages", []) if m.get("role") == "user"]
        content = users[-1]["content"] if users else []
        return [{"type": "text", "text": content}] if isinstance(content, str) else content

    @property
    def text(self) -> str:
        return "\n".join(p.get("text", "") for p in self.user_content if p.get("type") == "text")

    @property
    def image_urls(self) -> list[dict[str, Any]]:
        """The ``image_url`` objects ({"url", "detail"}) of the last user message."""
        return [p["image_url"] for p in self.user_content if p.get("type") == "image_url"]


def completion(text: str, model: str = "fake", prompt_tokens: int = 100, completion_tokens: int = 20) -> dict[str, Any]:
    """A chat.completion response body carrying ``text``."""
    return {
        "id": "chatcmpl-fake",
        "object": "chat.completion",
        "created": int(time.time()),
        "model": model,
        "choices": [
            {"index": 0, "message": {"role": "assistant", "content": text}, "finish_reason": "stop"}
        ],
        "usage": {
            "prompt_tokens": prompt_tokens,
            "completion_tokens": completion_tokens,
            "total_tokens": prompt_tokens + completion_tokens,
        },
    }


def error_body(status: int, message: str = "fake error") -> tuple[int, dict[str, Any]]:
    """An OpenAI-style error reply."""
    return status, {"error": {"message": message, "type": "fake_error", "code": str(status)}}


def scripted(*replies: Reply) -> Responder:
    """A responder giving ``replies`` in order, then repeating the last one."""
    lock = threading.Lock()
    state = {"i": 0}

    def respond(body: dict[str, Any]) -> Reply:
        with lock:
            i = min(state["i"], len(replies) - 1)
            state["i"] += 1
        return replies[i]

    return respond


# A phrase only the prompt of each question kind contains (``cgb.perception.prompts``).
KIND_MARKERS: dict[str, str] = {
    "query_analysis": '"anchor_classes"',
    "query_classification": '"verifiable"',
    "memory_retrieval_unverifiable": '"selected_image_ids"',
    "memory_retrieval_verifiable": '"find_or_not"',
    "oss_selection": "turned a full circle",
    "relation_parsing": "Choose one word",
    "sras_target_choice": "looked around near",
    "compare": '"images_same_or_not"',
    "fallback": '"match_query_id"',
    "good_views": '"reasoning_process"',
    "box_choice": '"object_id"',
    "size_limit": '"cut_off"',
    "image_selection": "These views were taken in one room",
    "category_judge": '"matching"',
}


def request_text(body: dict[str, Any]) -> str:
    """The text parts of a request body's last user message."""
    return Request("", {}, body).text


def kind_of(body: dict[str, Any]) -> str | None:
    """Which question kind a request body asks (by ``KIND_MARKERS``), or None."""
    text = request_text(body)
    hits = [kind for kind, marker in KIND_MARKERS.items() if marker in text]
    return hits[0] if len(hits) == 1 else None


def by_kind(replies: dict[str, Reply | Callable[[dict[str, Any]], Reply]], default: Reply | None = None) -> Responder:
    """A responder answering each question kind with its entry (a reply, or a function of the body).

    Requests of a kind not in ``replies`` get ``default`` (or a 400 naming the kind).
    """

    def respond(body: dict[str, Any]) -> Reply:
        kind = kind_of(body)
        reply = replies.get(kind, default) if kind is not None else default
        if reply is None:
            return error_body(400, f"no scripted reply for question kind {kind!r}")
        return reply(body) if callable(reply) else reply

    return respond


def without_json_schema(inner: Responder, *, also_json_object: bool = False) -> Responder:
    """A server that refuses ``response_format: json_schema`` (as llama.cpp and older vLLM do) with
    a 400, and with ``also_json_object`` refuses ``json_object`` too; other requests go to ``inner``."""
    refused = {"json_schema", "json_object"} if also_json_object else {"json_schema"}

    def respond(body: dict[str, Any]) -> Reply:
        kind = (body.get("response_format") or {}).get("type")
        if kind in refused:
            return error_body(400, f'response_format type must be one of "text" or "json_object", got {kind}'
                              if kind == "json_schema" else f"response_format {kind} is not supported")
        return inner(body)

    return respond


class FakeOpenAIServer:
    """Context manager running a chat-completions HTTP server on 127.0.0.1 (random port)."""

    def __init__(self, responder: Responder, *, prompt_tokens: int = 100, completion_tokens: int = 20) -> None:
        self.responder = responder
        self.prompt_tokens = prompt_tokens
        self.completion_tokens = completion_tokens
        self.requests: list[Request] = []
        self.errors: list[Exception] = []
        """Exceptions the responder raised (each answered with HTTP 500)."""
        self._lock = threading.Lock()
        self._closing = threading.Event()
        self._httpd: ThreadingHTTPServer | None = None
        self._thread: threading.Thread | None = None

    @property
    def base_url(self) -> str:
        if self._httpd is None:
            raise RuntimeError("FakeOpenAIServer is not running")
        return f"http://127.0.0.1:{self._httpd.server_address[1]}/v1"

    def __enter__(self) -> FakeOpenAIServer:
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: Any) -> None:  # keep test output quiet
                pass

            def do_POST(self) -> None:  # noqa: N802 - http.server's name
                length = int(self.headers.get("Content-Length") or 0)
                raw = self.rfile.read(length)
                try:
                    body = json.loads(raw or b"{}")
                except json.JSONDecodeError:
                    body = {"_raw": raw.decode("utf-8", "replace")}
                with server._lock:
                    server.requests.append(
                        Request(self.path, {k.lower(): v for k, v in self.headers.items()}, body))
                if not self.path.rstrip("/").endswith("/chat/completions"):
                    self._send(404, {"error": {"message": f"no route {self.path}"}}, {})
                    return
                try:
                    reply = server.responder(body)
                except Exception as exc:  # a broken responder shows up as a 500 and in .errors
                    server.errors.append(exc)
                    reply = error_body(500, f"responder raised {exc!r}")
                if isinstance(reply, Fault):
                    self._fault(reply, body)
                elif isinstance(reply, str):
                    self._send(200, completion(reply, body.get("model", "fake"),
                                               server.prompt_tokens, server.completion_tokens), {})
                else:
                    status, payload, *rest = reply
                    self._send(status, payload, rest[0] if rest else {})

            def _fault(self, f: Fault, body: dict[str, Any]) -> None:
                if f.mode == "echo_key":
                    auth = self.headers.get("Authorization", "")
                    self._send(*error_body(400, f"invalid request; you sent {auth}"), {})
                elif f.mode == "reset":
                    import socket
                    import struct

                    # SO_LINGER 0: close() sends a TCP reset instead of a clean end of stream.
                    self.connection.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
                    self.connection.close()
                    self.close_connection = True
                elif f.mode == "hang":
                    server._closing.wait(f.seconds)
                    self.close_connection = True
                elif f.mode == "trickle":
                    data = json.dumps(completion(f.text, body.get("model", "fake"))).encode()
                    raw = (f"HTTP/1.1 200 OK\r\nContent-Type: application/json\r\n"
                           f"Content-Length: {len(data)}\r\n\r\n").encode() + data
                    try:
                        for i in range(len(raw)):
                            self.wfile.write(raw[i:i + 1])
                            self.wfile.flush()
                            if server._closing.wait(f.seconds):
                                break
                    except OSError:
                        pass  # the client gave up
                    self.close_connection = True

            def _send(self, status: int, payload: Any, headers: dict[str, str]) -> None:
                data = payload.encode() if isinstance(payload, str) else json.dumps(payload).encode()
                try:
                    self.send_response(status)
                    if not any(k.lower() == "content-type" for k in headers):
                        self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(data)))
                    for k, v in headers.items():
                        self.send_header(k, v)
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the client gave up (timeout tests)

        class Server(ThreadingHTTPServer):
            request_queue_size = 128  # many episodes connecting at once: no refused connections

        self._httpd = Server(("127.0.0.1", 0), Handler)
        self._httpd.daemon_threads = True
        self._thread = threading.Thread(target=self._httpd.serve_forever, args=(0.02,), daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._closing.set()  # ends hanging and trickling replies
        if self._httpd is not None:
            self._httpd.shutdown()
            self._httpd.server_close()
        if self._thread is not None:
            self._thread.join(timeout=5)
        self._httpd = None
