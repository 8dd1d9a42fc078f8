"""``OpenAIVLM``: typed questions answered by an OpenAI-compatible chat-completions server.

GPT-4.1 by default (as the paper); any server that speaks the protocol (vLLM,
Ollama, a proxy) through ``base_url``. Prompts come from
``cgb.perception.prompts``, answers are read by ``cgb.perception.parsing``;
unusable output becomes an invalid answer that callers re-ask with feedback
(``ask_with_feedback``). Transport failures are retried here with exponential
backoff, at most ``max_retries`` times (429 honouring Retry-After, 5xx,
timeouts, connection resets, and 200 replies that are not a chat completion:
an HTML page, a body that is not JSON, no ``choices``); the client's own
retries are off so behaviour is deterministic. Every request is bounded in
total time (``cgb.perception.transport``: a server that trickles bytes cannot
hold it) by ``timeout`` or the run's ``--request-timeout``, and no retry starts
past the sample's deadline (``cgb.perception.limits``). A refused key (401/403)
or a missing one raises ``VLMAuthError``, which stops a run; other request
errors raise ``VLMError``. Only well-formed answers are cached
(``cgb.perception.cache``), so a re-run sends no request, needs no key and
costs nothing; a cache that cannot be opened, read or written is reported once
and the calls go on without it.

The API key is read from the environment variable ``api_key_env`` when the
first request is sent; it is never logged, cached, put in an error or a
result.
"""

from __future__ import annotations

import base64
import hashlib
import io
import json
import logging
import os
import sqlite3
import threading
import time
from pathlib import Path
from typing import Any, Literal

from PIL import Image

from cgb.once import OnceLRU
from cgb.perception import limits
from cgb.perception.cache import ResponseCache, cache_key, default_cache_path, image_hash
from cgb.perception.parsing import parse_answer
from cgb.perception.pricing import call_cost
from cgb.perception.prompts import PromptConfig, PromptSpec, render_prompt
from cgb.perception.questions import Answer, Question, Usage, VLMError
from cgb.perception.transport import deadline_client, request_deadline

log = logging.getLogger(__name__)

OPENAI_URL = "https://api.openai.com/v1"
_RETRY_STATUS = {408, 409, 429}
_DEFAULT = "default"


class VLMAuthError(VLMError):
    """The server refused the API key, or there is none: every later call would fail too."""

    fatal = True
    """Runners stop the whole run on it (``cgb.eval``)."""


class _BadReply(Exception):
    """A 200 reply that is not a usable chat completion (retried, never cached)."""

    def __init__(self, what: str, usage: Any = None) -> None:
        super().__init__(what)
        self.usage = usage


_warned: set[str] = set()
_warn_lock = threading.Lock()


def warn_once(key: str, message: str, *args: Any) -> None:
    """Log a warning the first time ``key`` is seen in this process."""
    with _warn_lock:
        if key in _warned:
            return
        _warned.add(key)
    log.warning(message, *args)


def _import_openai() -> Any:
    try:
        import openai
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise VLMError("the OpenAI backend needs the openai package: pip install -e .[openai]") from exc
    return openai


def encode_image(image: Image.Image, fmt: Literal["jpeg", "png"] = "jpeg", quality: int = 90) -> str:
    """A ``data:`` URL with the base64 JPEG or PNG of ``image``."""
    buf = io.BytesIO()
    if fmt == "jpeg":
        image.convert("RGB").save(buf, format="JPEG", quality=quality)
    elif fmt == "png":
        image.save(buf, format="PNG")
    else:
        raise ValueError(f"encode_image: format must be 'jpeg' or 'png', got {fmt!r}")
    return f"data:image/{fmt};base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _retry_after(exc: Any) -> float:
    """Seconds the server asked to wait (``Retry-After`` header), 0 when absent or unreadable."""
    try:
        value = exc.response.headers.get("retry-after")
        return max(0.0, float(value)) if value is not None else 0.0
    except (AttributeError, TypeError, ValueError):
        return 0.0


_CLIENTS = OnceLRU(8)


def _shared_client(openai: Any, key: str, base_url: str, timeout: float) -> Any:
    """One ``openai.OpenAI`` client per (endpoint, key, timeout) in this process.

    Episodes in flight and one after another share it and its connection pool (the
    client is thread-safe): a client of its own per episode cost ~25 ms of CPU to load
    the CA bundle and a new TLS connection per episode. The key is hashed in the lookup.
    """
    lookup = (openai.OpenAI, base_url, hashlib.sha256(key.encode()).hexdigest(), float(timeout))
    return _CLIENTS.get_or(lookup, lambda: openai.OpenAI(
        api_key=key, base_url=base_url, timeout=timeout, max_retries=0,
        http_client=deadline_client(openai, timeout),
    ))


class OpenAIVLM:
    """A ``VisionLanguageModel`` backed by a chat-completions endpoint."""

    def __init__(
        self,
        model: str = "gpt-4.1-2025-04-14",
        *,
        base_url: str | None = None,
        api_key_env: str = "OPENAI_API_KEY",
        detail: Literal["low", "high", "auto"] = "high",
        temperature: float = 0.1,
        top_p: float = 0.3,
        timeout: float = 60.0,
        max_retries: int = 4,
        backoff_base: float = 1.0,
        backoff_max: float = 60.0,
        cache: ResponseCache | Path | str | None = _DEFAULT,
        name: str | None = None,
        image_format: Literal["jpeg", "png"] = "jpeg",
        max_tokens: int | None = None,
        json_mode: bool = True,
        prompt_config: PromptConfig | None = None,
    ) -> None:
        if detail not in ("low", "high", "auto"):
            raise ValueError(f"OpenAIVLM: detail must be low, high or auto, got {detail!r}")
        if max_retries < 0:
            raise ValueError(f"OpenAIVLM: max_retries must be >= 0, got {max_retries}")
        self.model = model
        self.base_url = base_url.rstrip("/") if base_url else None
        self.api_key_env = api_key_env
        self.detail = detail
        self.temperature = temperature
        self.top_p = top_p
        self.timeout = timeout
        self.max_retries = max_retries
        self.backoff_base = backoff_base
        """Seconds before the first retry; doubled each time (tests use ~0)."""
        self.backoff_max = backoff_max
        self.image_format = image_format
        self.max_tokens = max_tokens
        self.json_mode = json_mode
        self.prompt_config = prompt_config or PromptConfig()
        self.name = name or f"openai:{model}/{detail}"
        if cache == _DEFAULT:
            cache = default_cache_path()
        self.cache: ResponseCache | None = cache if isinstance(cache, ResponseCache) else None
        if cache is not None and self.cache is None:
            try:
                self.cache = ResponseCache(cache)
            except (sqlite3.Error, OSError) as exc:
                self._cache_broken(Path(cache), exc)
        self.total = Usage(calls=0)
        """Usage summed over every ``ask`` of this instance (cached calls count 0 USD), plus the
        tokens and USD of billed replies that were rejected (``unanswered``)."""
        self.unanswered = Usage(calls=0)
        """Tokens and USD of replies the server billed but that gave no answer (malformed)."""
        self._client: Any = None
        self._key: str | None = None
        self._warned_price = False

    # -- public ----------------------------------------------------------------

    def ask(self, question: Question) -> Answer:
        """Render, look up the cache, else call the server (with retries); parse into the typed answer."""
        spec = render_prompt(question, self.prompt_config)
        key = cache_key(
            model=self.model,
            base_url=self.base_url or OPENAI_URL,
            params=self._params(question),
            system=spec.system,
            text=spec.text,
            image_hashes=[image_hash(im) for im in spec.images],
        )
        hit = self._cache_get(key)
        if hit is not None:
            answer = parse_answer(question, hit.text)
            answer.usage = Usage(
                prompt_tokens=hit.prompt_tokens, completion_tokens=hit.completion_tokens, cost_usd=0.0, cached=True
            )
            return self._count(answer)
        urls = [encode_image(im, self.image_format) for im in spec.images]
        text, prompt_tokens, completion_tokens = self._complete(self._messages(spec, urls))
        self._cache_put(key, text, prompt_tokens, completion_tokens)
        cost, note = call_cost(self.model, prompt_tokens, completion_tokens)
        if note and not self._warned_price:
            log.warning("%s", note)
            self._warned_price = True
        answer = parse_answer(question, text)
        answer.usage = Usage(prompt_tokens=prompt_tokens, completion_tokens=completion_tokens, cost_usd=cost)
        return self._count(answer)

    # A broken, locked or read-only cache must not lose a paid answer or stop a run: warn once
    # (per file and process) and go on without it.
    def _cache_broken(self, path: Path, exc: Exception) -> None:
        warn_once(f"cache:{path}", "response cache %s unusable (%s); going on without it", path, exc)
        self.cache = None

    def _cache_get(self, key: str) -> Any:
        if self.cache is None:
            return None
        try:
            return self.cache.get(key)
        except (sqlite3.Error, OSError) as exc:
            self._cache_broken(self.cache.path, exc)
            return None

    def _cache_put(self, key: str, text: str, prompt_tokens: int, completion_tokens: int) -> None:
        if self.cache is None or not text.strip():  # an empty reply is no answer worth keeping
            return
        try:
            self.cache.put(key, text, model=self.model, prompt_tokens=prompt_tokens, completion_tokens=completion_tokens)
        except (sqlite3.Error, OSError) as exc:
            self._cache_broken(self.cache.path, exc)

    def _count(self, answer: Answer) -> Answer:
        u = answer.usage
        assert u is not None
        self.total.calls += 1
        self.total.prompt_tokens += u.prompt_tokens
        self.total.completion_tokens += u.completion_tokens
        self.total.cost_usd += u.cost_usd
        return answer

    def __getstate__(self) -> dict[str, Any]:
        # Workers rebuild the client (and re-read the key) themselves.
        state = dict(self.__dict__)
        state["_client"] = None
        state["_key"] = None
        return state

    def __repr__(self) -> str:
        return f"OpenAIVLM(model={self.model!r}, base_url={self.base_url!r}, detail={self.detail!r})"

    # -- request -----------------------------------------------------------------

    def _params(self, question: Question) -> dict[str, Any]:
        """What goes into the cache key besides the prompt (never the key)."""
        return {
            "temperature": self.temperature,
            "top_p": self.top_p,
            "detail": self.detail,
            "image_format": self.image_format,
            "max_tokens": self.max_tokens,
            "json_mode": self.json_mode,
            "repeat": question.repeat,
        }

    def _messages(self, spec: PromptSpec, urls: list[str]) -> list[dict[str, Any]]:
        content: list[dict[str, Any]] = [{"type": "text", "text": spec.text}]
        content += [{"type": "image_url", "image_url": {"url": u, "detail": self.detail}} for u in urls]
        return [{"role": "system", "content": spec.system}, {"role": "user", "content": content}]

    def _scrub(self, text: str) -> str:
        return text.replace(self._key, "***") if self._key else text

    def _where(self) -> str:
        return f"{self.model} at {self.base_url or OPENAI_URL}"

    def _get_client(self) -> Any:
        if self._client is None:
            openai = _import_openai()
            key = os.environ.get(self.api_key_env, "").strip()
            if not key:
                if self.base_url is None:
                    raise VLMAuthError(
                        f"{self._where()}: no API key; set the environment variable {self.api_key_env}"
                    )
                key = "not-needed"  # local OpenAI-compatible servers often take any key
            self._key = key
            self._client = _shared_client(openai, key, self.base_url or OPENAI_URL, self.timeout)
        return self._client

    def _complete(self, messages: list[dict[str, Any]]) -> tuple[str, int, int]:
        """(text, prompt tokens, completion tokens) of one chat completion, retrying transient errors."""
        openai = _import_openai()
        client = self._get_client()
        kwargs: dict[str, Any] = {
            "model": self.model,
            "messages": messages,
            "temperature": self.temperature,
            "top_p": self.top_p,
        }
        if self.json_mode:
            kwargs["response_format"] = {"type": "json_object"}
        if self.max_tokens is not None:
            kwargs["max_tokens"] = self.max_tokens
        last = ""
        for attempt in range(self.max_retries + 1):
            limits.check(f"before VLM request to {self._where()}")
            timeout = limits.request_timeout(self.timeout)
            wait = 0.0
            try:
                with request_deadline(timeout):
                    resp = client.chat.completions.create(**kwargs, timeout=timeout)
                return self._read(resp)
            except (openai.AuthenticationError, openai.PermissionDeniedError) as exc:
                raise VLMAuthError(
                    f"{self._where()}: the server refused the API key (HTTP {exc.status_code}); "
                    f"check the environment variable {self.api_key_env}"
                ) from None
            except openai.APIStatusError as exc:
                if exc.status_code not in _RETRY_STATUS and exc.status_code < 500:
                    raise VLMError(
                        f"{self._where()}: request rejected (HTTP {exc.status_code}): {self._scrub(str(exc.message))[:300]}"
                    ) from None
                last = f"HTTP {exc.status_code}"
                wait = _retry_after(exc)
            except openai.APITimeoutError:
                last = f"timeout after {timeout:g} s"
            except openai.APIConnectionError as exc:
                last = f"connection error ({self._scrub(str(exc))[:200]})"
            except _BadReply as exc:
                self._bill_unanswered(exc.usage)
                last = str(exc)
            except (json.JSONDecodeError, UnicodeDecodeError) as exc:  # the client could not decode the body
                last = f"the reply body is not valid JSON ({self._scrub(str(exc))[:120]})"
            if attempt < self.max_retries:
                # The server's Retry-After (429s) wins over our backoff when longer, within backoff_max.
                delay = min(self.backoff_max, max(self.backoff_base * 2**attempt, wait))
                left = limits.remaining()
                if left is not None and left <= delay:
                    break  # no time for another attempt within the sample's budget
                log.warning("%s: %s; retry %d/%d in %.2f s", self._where(), last, attempt + 1, self.max_retries, delay)
                time.sleep(delay)
        limits.check(f"VLM request to {self._where()} (last: {last})")
        raise VLMError(f"{self._where()}: failed after {attempt + 1} attempts (last: {last})")

    def _bill_unanswered(self, usage: Any) -> None:
        prompt, completion = _tokens(usage)
        if prompt or completion:
            cost, _ = call_cost(self.model, prompt, completion)
            for u in (self.unanswered, self.total):
                u.prompt_tokens += prompt
                u.completion_tokens += completion
                u.cost_usd += cost

    def _read(self, resp: Any) -> tuple[str, int, int]:
        """(text, tokens) of a chat completion; ``_BadReply`` for anything else (an HTML page ...)."""
        if isinstance(resp, (str, bytes)) or not hasattr(resp, "choices"):
            kind = "text" if isinstance(resp, (str, bytes)) else type(resp).__name__
            head = resp[:60] if isinstance(resp, str) else ""
            raise _BadReply(f"HTTP 200 but the body is not a chat completion ({kind}: {head!r})")
        usage = getattr(resp, "usage", None)
        choices = resp.choices or []
        if not choices:
            raise _BadReply("HTTP 200 but the reply has no choices", usage)
        message = getattr(choices[0], "message", None)
        text = getattr(message, "content", None)
        if not isinstance(text, str):
            raise _BadReply("HTTP 200 but the reply's message has no text content", usage)
        prompt, completion = _tokens(usage)
        return text, prompt, completion


def _tokens(usage: Any) -> tuple[int, int]:
    if usage is None:
        return 0, 0
    try:
        return int(getattr(usage, "prompt_tokens", 0) or 0), int(getattr(usage, "completion_tokens", 0) or 0)
    except (TypeError, ValueError):
        return 0, 0
