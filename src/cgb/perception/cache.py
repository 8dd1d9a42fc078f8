"""SQLite cache of VLM responses, so a re-run of an experiment costs nothing.

The key is a sha256 over everything that decides the response: model, base
URL, request parameters, system and user text, and the hashes of the attached
images (pixels, not file names). API keys are never part of a key or a row.
The database runs in WAL mode with a busy timeout, so several processes (the
evaluation pool) can read and write it at once; each call opens its own
short-lived connection, which also makes the cache safe to pass to workers.
"""

from __future__ import annotations

import hashlib
import json
import os
import sqlite3
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

_SCHEMA = """
CREATE TABLE IF NOT EXISTS responses (
    key TEXT PRIMARY KEY,
    model TEXT NOT NULL,
    text TEXT NOT NULL,
    prompt_tokens INTEGER NOT NULL,
    completion_tokens INTEGER NOT NULL,
    created REAL NOT NULL
)
"""


def default_cache_path() -> Path:
    """``$CGB_CACHE_DIR/vlm.sqlite``, else ``~/.cache/cgb/vlm.sqlite``."""
    root = os.environ.get("CGB_CACHE_DIR")
    base = Path(root).expanduser() if root else Path.home() / ".cache" / "cgb"
    return base / "vlm.sqlite"


def image_hash(image: Image.Image | np.ndarray) -> str:
    """sha256 of an image's mode, size and pixels."""
    if isinstance(image, np.ndarray):
        arr = np.ascontiguousarray(image)
        head = f"ndarray:{arr.dtype}:{arr.shape}".encode()
        data = arr.tobytes()
    else:
        head = f"pil:{image.mode}:{image.size}".encode()
        data = image.tobytes()
    h = hashlib.sha256(head)
    h.update(data)
    return h.hexdigest()


def cache_key(
    *,
    model: str,
    base_url: str | None,
    params: Mapping[str, Any],
    system: str,
    text: str,
    image_hashes: Iterable[str],
) -> str:
    """sha256 hex of the request's content (no secrets may be passed here)."""
    payload = {
        "model": model,
        "base_url": base_url or "",
        "params": dict(params),
        "system": system,
        "text": text,
        "images": list(image_hashes),
    }
    blob = json.dumps(payload, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(blob.encode()).hexdigest()


@dataclass(frozen=True)
class CachedResponse:
    """A stored response: the model's raw text and the tokens the original call used."""

    text: str
    prompt_tokens: int
    completion_tokens: int


class ResponseCache:
    """Key -> response store in one SQLite file (created on first use)."""

    def __init__(self, path: str | Path | None = None, *, timeout: float = 30.0) -> None:
        self.path = Path(path) if path is not None else default_cache_path()
        self.timeout = timeout
        self.path.parent.mkdir(parents=True, exist_ok=True)
        con = self._connect()
        try:
            con.execute("PRAGMA journal_mode=WAL")
            with con:
                con.execute(_SCHEMA)
        finally:
            con.close()

    def _connect(self) -> sqlite3.Connection:
        try:
            con = sqlite3.connect(self.path, timeout=self.timeout)
        except sqlite3.Error as exc:
            raise OSError(f"response cache {self.path}: cannot open ({exc})") from exc
        con.execute(f"PRAGMA busy_timeout={int(self.timeout * 1000)}")
        return con

    def get(self, key: str) -> CachedResponse | None:
        con = self._connect()
        try:
            row = con.execute(
                "SELECT text, prompt_tokens, completion_tokens FROM responses WHERE key = ?", (key,)
            ).fetchone()
        finally:
            con.close()
        return None if row is None else CachedResponse(row[0], int(row[1]), int(row[2]))

    def put(self, key: str, text: str, *, model: str, prompt_tokens: int = 0, completion_tokens: int = 0) -> None:
        con = self._connect()
        try:
            with con:
                con.execute(
                    "INSERT OR REPLACE INTO responses VALUES (?, ?, ?, ?, ?, ?)",
                    (key, model, text, int(prompt_tokens), int(completion_tokens), time.time()),
                )
        finally:
            con.close()

    def __len__(self) -> int:
        con = self._connect()
        try:
            return int(con.execute("SELECT COUNT(*) FROM responses").fetchone()[0])
        finally:
            con.close()

    def stats(self) -> dict[str, Any]:
        """Rows and stored tokens per model: {"path", "rows", "models": {model: {rows, prompt_tokens, completion_tokens}}}."""
        con = self._connect()
        try:
            rows = con.execute(
                "SELECT model, COUNT(*), SUM(prompt_tokens), SUM(completion_tokens) FROM responses GROUP BY model"
            ).fetchall()
        finally:
            con.close()
        models = {m: {"rows": int(n), "prompt_tokens": int(p or 0), "completion_tokens": int(c or 0)}
                  for m, n, p, c in rows}
        return {"path": str(self.path), "rows": sum(v["rows"] for v in models.values()), "models": models}

    def __repr__(self) -> str:
        return f"ResponseCache({str(self.path)!r})"
