"""An HTTP transport for the ``openai`` client that bounds each request's total time.

httpx's timeouts apply to each socket operation: a server that sends one byte
every 20 s never trips a 60 s read timeout, so a single request could take
forever. ``deadline_client(...)`` gives the client a transport whose every
connect, read and write waits at most until the request's deadline, set with
``request_deadline(seconds)`` around the call (a context variable, so threads
do not share it). Past the deadline an operation raises the transport's
``ReadTimeout``, which the client reports as a timeout like any other.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from typing import Any

_DEADLINE: ContextVar[float | None] = ContextVar("cgb_request_deadline", default=None)


@contextmanager
def request_deadline(seconds: float) -> Iterator[None]:
    """Requests sent in the block must finish within ``seconds`` in total."""
    token = _DEADLINE.set(time.monotonic() + float(seconds))
    try:
        yield
    finally:
        _DEADLINE.reset(token)


def _bounded(timeout: float | None, exc: type[Exception]) -> float | None:
    d = _DEADLINE.get()
    if d is None:
        return timeout
    left = d - time.monotonic()
    if left <= 0:
        raise exc("request deadline passed")
    return left if timeout is None else min(timeout, left)


class _Stream:
    """A network stream whose operations never wait past the request deadline."""

    def __init__(self, inner: Any, errors: Any) -> None:
        self._inner, self._errors = inner, errors

    def read(self, max_bytes: int, timeout: float | None = None) -> bytes:
        return self._inner.read(max_bytes, _bounded(timeout, self._errors.ReadTimeout))

    def write(self, buffer: bytes, timeout: float | None = None) -> None:
        self._inner.write(buffer, _bounded(timeout, self._errors.WriteTimeout))

    def close(self) -> None:
        self._inner.close()

    def start_tls(self, ssl_context: Any, server_hostname: str | None = None,
                  timeout: float | None = None) -> _Stream:
        t = _bounded(timeout, self._errors.ConnectTimeout)
        return _Stream(self._inner.start_tls(ssl_context, server_hostname, t), self._errors)

    def get_extra_info(self, info: str) -> Any:
        return self._inner.get_extra_info(info)


class _Backend:
    """A network backend handing out deadline-bounded streams."""

    def __init__(self, inner: Any, errors: Any) -> None:
        self._inner, self._errors = inner, errors

    def connect_tcp(self, host: str, port: int, timeout: float | None = None, **kw: Any) -> _Stream:
        t = _bounded(timeout, self._errors.ConnectTimeout)
        return _Stream(self._inner.connect_tcp(host, port, t, **kw), self._errors)

    def connect_unix_socket(self, path: str, timeout: float | None = None, **kw: Any) -> _Stream:
        t = _bounded(timeout, self._errors.ConnectTimeout)
        return _Stream(self._inner.connect_unix_socket(path, t, **kw), self._errors)

    def sleep(self, seconds: float) -> None:
        self._inner.sleep(seconds)


def deadline_client(openai: Any, timeout: float) -> Any:
    """An ``openai.DefaultHttpxClient`` whose transport honours ``request_deadline``.

    Falls back to the client's default transport (per-operation timeouts only)
    when the installed HTTP library does not expose its connection pool.
    """
    import importlib

    client = openai.DefaultHttpxClient(timeout=timeout)
    transports = [getattr(client, "_transport", None), *getattr(client, "_mounts", {}).values()]
    for transport in transports:  # the direct pool and any proxy pools from the environment
        pool = getattr(transport, "_pool", None)
        inner = getattr(pool, "_network_backend", None)
        if inner is None or isinstance(inner, _Backend):
            continue
        core = importlib.import_module(type(inner).__module__.split(".")[0])  # httpcore or its fork
        pool._network_backend = _Backend(inner, core)
    return client
