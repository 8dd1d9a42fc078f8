"""``OpenAIVLM``: typed questions answered by an OpenAI-compatible chat-completions server.

GPT-4.1 by default (as the paper); any server that speaks the protocol (vLLM,
Ollama, a proxy) through ``base_url``. Prompts come from
``cgb.perception.prompts``; each request asks for the answer's JSON schema
(``response_format: json_schema``, ``cgb.perception.schemas``), and a server
that refuses it gets ``json_object`` (then no format) from then on: detected
once per endpoint and model in a process, logged once and recorded in
``response_formats`` / ``format_note``.

Every reply is read (``cgb.perception.parsing``) before anything is kept. A
reply that does not parse into the question's answer type at all (no JSON
object, an object without the answer's fields, ``max_reply_chars`` of junk) is
*malformed*: retried like a transport fault, and if every attempt is malformed
the call raises ``VLMError``, so the sample is recorded failed and a rerun asks
again. A well-formed reply whose values cannot be used (an id that was not
shown) is an invalid answer that callers re-ask with feedback
(``ask_with_feedback``). Only valid answers are cached (``cgb.perception.cache``),
so a re-run sends no request, needs no key and costs nothing; a cached entry
that does not parse is asked again. A cache that cannot be opened, read or
written is reported once and the calls go on without it.

Transport failures are retried at most ``max_retries`` times (429, 5xx,
timeouts, connection resets, 200 replies that are not a chat completion or are
malformed) after a full-jitter exponential delay that honours ``retry-after-ms``
and ``Retry-After`` (``cgb.perception.backoff``); the client's own retries are
off. Every request is bounded in total time (``cgb.perception.transport``) by
``timeout`` or the run's ``--request-timeout``; no retry starts and no wait for
the run's rate limit (``--rpm``/``--tpm``, ``cgb.perception.ratelimit``) lasts
past the sample's deadline (``cgb.limits``). A refused key (401/403)
or a missing one raises ``VLMAuthError``, which stops a run; other request
errors raise ``VLMError``.

The API key is read from the environment variable ``api_key_env`` when the
first request is sent; it is never logged, cached, put in an error or a
result: any reply text, error or log line is scrubbed of it first, so a server
that echoes the key gets it nowhere.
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
from collections import Counter
from pathlib import Path
from typing import Any, Literal, cast

from PIL import Image

from cgb import limits
from cgb.once import OnceLRU
from cgb.perception import ratelimit
from cgb.perception.backoff import Backoff, retry_after
from cgb.perception.cache import ResponseCache, cache_key, default_cache_path, image_hash
from cgb.perception.parsing import parse_reply
from cgb.perception.pricing import call_cost
from cgb.perception.prompts import PromptConfig, PromptSpec, render_prompt
from cgb.perception.questions import NO_USAGE, A, Answer, Question, Usage, VLMError
from cgb.perception.schemas import MODES, refuses_format, response_format
from cgb.perception.transport import deadline_client, request_deadline

log = logging.getLogger(__name__)

OPENAI_URL = "https://api.openai.com/v1"
_RETRY_STATUS = {408, 409, 429}
_DEFAULT = "default"
_NO_KEY = "not-needed"  # sent to local servers that take any key (nothing to scrub)


class VLMAuthError(VLMError):
    """The server refused the API key, or there is none: every later call would fail too."""

    fatal = True
    """Runners stop the whole run on it (``cgb.run``)."""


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


# (endpoint, model) -> the response format its server took, once one was refused (this process).
_FORMATS: dict[tuple[str, str], str] = {}
_FORMATS_LOCK = threading.Lock()


def known_format(base_url: str, model: str, wanted: str) -> str:
    """The format to send: ``wanted``, or a less constrained one the endpoint fell back to."""
    with _FORMATS_LOCK:
        seen = _FORMATS.get((base_url, model), wanted)
    return MODES[max(MODES.index(wanted), MODES.index(seen))]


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
        backoff_seed: int | None = None,
        cache: ResponseCache | Path | str | None = _DEFAULT,
        name: str | None = None,
        image_format: Literal["jpeg", "png"] = "jpeg",
        max_tokens: int | None = None,
        json_mode: bool = True,
        response_format: str = "json_schema",
        max_reply_chars: int = 200_000,
        rate_limit: ratelimit.RateLimit | None = None,
        prompt_config: PromptConfig | None = None,
    ) -> None:
        if detail not in ("low", "high", "auto"):
            raise ValueError(f"OpenAIVLM: detail must be low, high or auto, got {detail!r}")
        if max_retries < 0:
            raise ValueError(f"OpenAIVLM: max_retries must be >= 0, got {max_retries}")
        if response_format not in MODES:
            raise ValueError(f"OpenAIVLM: response_format must be one of {', '.join(MODES)}, got {response_format!r}")
        self.model = model
        self.base_url = base_url.rstrip("/") if base_url else None
        self.api_key_env = api_key_env
        self.detail = detail
        self.temperature = temperature
        self.top_p = top_p
        self.timeout = timeout
        self.max_retries = max_retries
        self.backoff = Backoff(backoff_base, backoff_max, backoff_seed)
        """Full-jitter delays before retries (``backoff_base`` s for the first, doubled each time, at
        most ``backoff_max``; tests use ~0)."""
        self.image_format = image_format
        self.max_tokens = max_tokens
        self.response_format = response_format if json_mode else "none"
        """What is asked for first: ``json_schema`` (default), ``json_object`` or ``none``
        (``json_mode=False``)."""
        self.max_reply_chars = int(max_reply_chars)
        """A longer reply is malformed (never parsed, never cached)."""
        self.rate_limit = rate_limit
        """This instance's own limits; a run's shared ones (``limits.current().rate``) win."""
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
        self.total = NO_USAGE
        """Usage summed over every ``ask`` of this instance (cached calls count 0 USD), plus the
        tokens and USD of billed replies that were rejected (``unanswered``)."""
        self.unanswered = NO_USAGE
        """Tokens and USD of replies the server billed but that gave no answer (malformed)."""
        self.response_formats: Counter[str] = Counter()
        """Answered requests per response format sent (``json_schema``, ``json_object``, ``none``)."""
        self.format_note: str | None = None
        """Why this instance fell back to a less constrained format, when it did."""
        self.rate_wait_s = 0.0
        """Seconds spent waiting for the rate limit's buckets."""
        self._client: Any = None
        self._key: str | None = None
        self._warned_price = False
        self._lock = threading.Lock()

    # -- public ----------------------------------------------------------------

    def ask(self, question: Question[A]) -> A:
        """Render, look up the cache, else call the server (with retries); parse into the typed answer."""
        spec = render_prompt(question, self.prompt_config)
        key = cache_key(
            model=self.model,
            base_url=self._endpoint(),
            params=self._params(question),
            system=spec.system,
            text=spec.text,
            image_hashes=[image_hash(im) for im in spec.images],
        )
        hit = self._cache_get(key)
        if hit is not None:
            answer, _ = parse_reply(question, self._scrub(hit.text), max_chars=self.max_reply_chars)
            if answer.valid:  # an entry that does not parse (an older version kept it) is asked again
                answer.usage = Usage(prompt_tokens=hit.prompt_tokens, completion_tokens=hit.completion_tokens,
                                     cost_usd=0.0, cached=True)
                return cast(A, self._count(answer))
        urls = [encode_image(im, self.image_format) for im in spec.images]
        answer, prompt_tokens, completion_tokens = self._complete(question, spec, urls)
        if answer.valid:
            self._cache_put(key, answer.raw, prompt_tokens, completion_tokens)
        cost, note = call_cost(self.model, prompt_tokens, completion_tokens)
        if note and not self._warned_price:
            log.warning("%s", note)
            self._warned_price = True
        answer.usage = Usage(prompt_tokens=prompt_tokens, completion_tokens=completion_tokens, cost_usd=cost)
        return cast(A, self._count(answer))  # parsed into the question's answer type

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
        if self.cache is None:
            return
        try:
            self.cache.put(key, self._scrub(text), model=self.model, prompt_tokens=prompt_tokens,
                           completion_tokens=completion_tokens)
        except (sqlite3.Error, OSError) as exc:
            self._cache_broken(self.cache.path, exc)

    def _count(self, answer: Answer) -> Answer:
        assert answer.usage is not None
        with self._lock:
            self.total = self.total + answer.usage
        return answer

    def __getstate__(self) -> dict[str, Any]:
        # Workers rebuild the client (and re-read the key) themselves.
        state = dict(self.__dict__)
        state["_client"] = None
        state["_key"] = None
        del state["_lock"]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._lock = threading.Lock()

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
            "response_format": self.response_format,
            "repeat": question.repeat,
        }

    def _endpoint(self) -> str:
        return self.base_url or OPENAI_URL

    def _messages(self, spec: PromptSpec, urls: list[str]) -> list[dict[str, Any]]:
        content: list[dict[str, Any]] = [{"type": "text", "text": spec.text}]
        content += [{"type": "image_url", "image_url": {"url": u, "detail": self.detail}} for u in urls]
        return [{"role": "system", "content": spec.system}, {"role": "user", "content": content}]

    def _scrub(self, text: str) -> str:
        """``text`` with the API key replaced by ``***`` (replies, errors, log lines, cached text)."""
        key = self._key or os.environ.get(self.api_key_env, "").strip()
        if not key or key == _NO_KEY or not text:
            return text
        return text.replace(key, "***")

    def _where(self) -> str:
        return f"{self.model} at {self._endpoint()}"

    def _get_client(self) -> Any:
        if self._client is None:
            openai = _import_openai()
            key = os.environ.get(self.api_key_env, "").strip()
            if not key:
                if self.base_url is None:
                    raise VLMAuthError(
                        f"{self._where()}: no API key; set the environment variable {self.api_key_env}"
                    )
                key = _NO_KEY  # local OpenAI-compatible servers often take any key
            self._key = key
            self._client = _shared_client(openai, key, self._endpoint(), self.timeout)
        return self._client

    def _fall_back(self, refused: str, message: str) -> None:
        """The server refused ``refused`` as response format: use the next one from now on."""
        nxt = MODES[MODES.index(refused) + 1]
        with _FORMATS_LOCK:
            key = (self._endpoint(), self.model)
            if MODES.index(_FORMATS.get(key, refused)) <= MODES.index(refused):
                _FORMATS[key] = nxt
        self.format_note = f"{self._where()} refused response_format {refused} ({message[:160]}); sent {nxt}"
        warn_once(f"format:{self._endpoint()}:{self.model}:{refused}", "%s", self.format_note)

    def _complete(self, question: Question, spec: PromptSpec, urls: list[str]) -> tuple[Answer, int, int]:
        """(answer, prompt tokens, completion tokens) of one chat completion, retrying transient errors
        and malformed replies; the answer is valid or well-formed-but-invalid."""
        openai = _import_openai()
        client = self._get_client()
        kwargs: dict[str, Any] = {
            "model": self.model,
            "messages": self._messages(spec, urls),
            "temperature": self.temperature,
            "top_p": self.top_p,
        }
        if self.max_tokens is not None:
            kwargs["max_tokens"] = self.max_tokens
        bucket = limits.current().rate or ratelimit.open_bucket(self.rate_limit)
        estimate = 0
        if bucket is not None:
            estimate = ratelimit.estimate_tokens([spec.system, spec.text], [im.size for im in spec.images],
                                                 self.detail, self.max_tokens)
        last = ""
        attempt = 0
        while attempt <= self.max_retries:
            limits.check(f"before VLM request to {self._where()}")
            fmt = known_format(self._endpoint(), self.model, self.response_format)
            kwargs.pop("response_format", None)
            if (rf := response_format(question, fmt)) is not None:
                kwargs["response_format"] = rf
            if bucket is not None:
                waited = ratelimit.wait_for(bucket, {ratelimit.REQUESTS: 1, ratelimit.TOKENS: estimate},
                                            f"VLM request to {self._where()}")
                with self._lock:
                    self.rate_wait_s += waited
            timeout = limits.request_timeout(self.timeout)
            wait: float | None = None
            used = 0  # tokens the server reports for this attempt
            try:
                with request_deadline(timeout):
                    resp = client.chat.completions.create(**kwargs, timeout=timeout)
                text, prompt, completion = self._read(resp)
                used = prompt + completion
                answer, malformed = parse_reply(question, self._scrub(text), max_chars=self.max_reply_chars)
                if malformed is None:
                    self._settle(bucket, estimate, used)
                    with self._lock:
                        self.response_formats[fmt] += 1
                    return answer, prompt, completion
                self._bill_unanswered(prompt, completion)
                last = f"HTTP 200 but the reply is no {question.kind} answer: {malformed}"
            except (openai.AuthenticationError, openai.PermissionDeniedError) as exc:
                raise VLMAuthError(
                    f"{self._where()}: the server refused the API key (HTTP {exc.status_code}); "
                    f"check the environment variable {self.api_key_env}"
                ) from None
            except openai.APIStatusError as exc:
                message = self._scrub(str(exc.message))
                if fmt != "none" and refuses_format(exc.status_code, message, fmt):
                    self._settle(bucket, estimate, 0)
                    self._fall_back(fmt, message)
                    continue  # the same attempt again in the next format (not counted as a retry)
                if exc.status_code not in _RETRY_STATUS and exc.status_code < 500:
                    raise VLMError(
                        f"{self._where()}: request rejected (HTTP {exc.status_code}): {message[:300]}"
                    ) from None
                last = f"HTTP {exc.status_code}"
                wait = retry_after(getattr(getattr(exc, "response", None), "headers", None))
            except openai.APITimeoutError:
                last = f"timeout after {timeout:g} s"
                used = estimate  # the server may have spent them
            except openai.APIConnectionError as exc:
                last = f"connection error ({self._scrub(str(exc))[:200]})"
            except _BadReply as exc:
                prompt, completion = _tokens(exc.usage)
                used = prompt + completion
                self._bill_unanswered(prompt, completion)
                last = self._scrub(str(exc))
            except (json.JSONDecodeError, UnicodeDecodeError) as exc:  # the client could not decode the body
                last = f"the reply body is not valid JSON ({self._scrub(str(exc))[:120]})"
            self._settle(bucket, estimate, used)
            last = last[:300]
            if attempt < self.max_retries:
                delay = self.backoff.delay(attempt, wait)
                left = limits.remaining()
                if left is not None and left <= delay:
                    break  # no time for another attempt within the sample's budget
                log.warning("%s: %s; retry %d/%d in %.2f s", self._where(), last, attempt + 1, self.max_retries,
                            delay)
                time.sleep(delay)
            attempt += 1
        limits.check(f"VLM request to {self._where()} (last: {last})")
        raise VLMError(f"{self._where()}: no usable reply after {min(attempt + 1, self.max_retries + 1)} "
                       f"attempts (last: {last})")

    def _settle(self, bucket: Any, estimate: int, used: int) -> None:
        """Correct the token bucket with what the call really used (``estimate`` was taken)."""
        if bucket is not None and estimate != used:
            bucket.adjust(ratelimit.TOKENS, estimate - used)

    def _bill_unanswered(self, prompt: int, completion: int) -> None:
        if prompt or completion:
            cost, _ = call_cost(self.model, prompt, completion)
            bill = Usage(prompt_tokens=prompt, completion_tokens=completion, cost_usd=cost, calls=0)
            with self._lock:
                self.unanswered = self.unanswered + bill
                self.total = self.total + bill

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
