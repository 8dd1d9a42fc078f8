"""ResponseCache: keys, round trips, default location, several processes at once."""

from __future__ import annotations

import multiprocessing as mp
import sqlite3
from pathlib import Path

import numpy as np
from PIL import Image

from cgb.perception.cache import ResponseCache, cache_key, default_cache_path, image_hash
from cgb.perception.pricing import call_cost, price_of


def _key(**over) -> str:
    args = {"model": "m", "base_url": "http://x/v1", "params": {"temperature": 0.1}, "system": "s",
            "text": "t", "image_hashes": ["a", "b"]}
    args.update(over)
    return cache_key(**args)


def test_key_depends_on_every_part() -> None:
    base = _key()
    assert base == _key()
    assert len(base) == 64
    variants = [_key(model="m2"), _key(base_url=None), _key(params={"temperature": 0.2}), _key(system="S"),
                _key(text="T"), _key(image_hashes=["b", "a"]), _key(image_hashes=["a"])]
    assert len({base, *variants}) == len(variants) + 1


def test_image_hash_is_pixel_based() -> None:
    a = Image.new("RGB", (8, 6), (1, 2, 3))
    b = Image.new("RGB", (8, 6), (1, 2, 3))
    c = Image.new("RGB", (8, 6), (1, 2, 4))
    assert image_hash(a) == image_hash(b) != image_hash(c)
    assert image_hash(Image.new("RGB", (6, 8), (1, 2, 3))) != image_hash(a)
    assert image_hash(np.zeros((2, 2, 3), np.uint8)) != image_hash(np.zeros((2, 2, 3), np.uint16))


def test_roundtrip_and_wal(tmp_path: Path) -> None:
    cache = ResponseCache(tmp_path / "sub" / "vlm.sqlite")
    assert cache.get("k") is None
    cache.put("k", '{"a": 1}', model="m", prompt_tokens=10, completion_tokens=3)
    hit = cache.get("k")
    assert hit is not None and hit.text == '{"a": 1}' and (hit.prompt_tokens, hit.completion_tokens) == (10, 3)
    cache.put("k", "again", model="m")
    assert cache.get("k").text == "again" and len(cache) == 1
    # A second instance (another process's view) sees the row.
    assert ResponseCache(cache.path).get("k").text == "again"
    mode = sqlite3.connect(cache.path).execute("PRAGMA journal_mode").fetchone()[0]
    assert mode == "wal"


def test_default_path(monkeypatch, tmp_path: Path) -> None:
    monkeypatch.setenv("CGB_CACHE_DIR", str(tmp_path / "c"))
    assert default_cache_path() == tmp_path / "c" / "vlm.sqlite"
    monkeypatch.delenv("CGB_CACHE_DIR")
    monkeypatch.setenv("HOME", str(tmp_path))
    assert default_cache_path() == tmp_path / ".cache" / "cgb" / "vlm.sqlite"


def _writer(path: str, worker: int, n: int) -> None:
    cache = ResponseCache(path)
    for i in range(n):
        cache.put(f"{worker}-{i}", f"text {worker} {i}", model="m", prompt_tokens=i)
        assert cache.get(f"{worker}-{i}") is not None


def test_several_processes(tmp_path: Path) -> None:
    path = str(tmp_path / "vlm.sqlite")
    ResponseCache(path)
    ctx = mp.get_context("spawn")
    procs = [ctx.Process(target=_writer, args=(path, w, 40)) for w in range(3)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(60)
        assert p.exitcode == 0
    cache = ResponseCache(path)
    assert len(cache) == 120
    assert cache.get("2-39").text == "text 2 39"


def test_prices() -> None:
    assert price_of("gpt-4.1-2025-04-14") == (2.00, 8.00)
    assert price_of("gpt-4.1-mini-2025-04-14") == (0.40, 1.60)
    assert price_of("gpt-4o") == (2.50, 10.00)
    assert price_of("gpt-4o-mini") == (0.15, 0.60)
    assert price_of("openai/gpt-4o-mini") == (0.15, 0.60)
    assert price_of("gpt-4.10") is None
    cost, note = call_cost("gpt-4.1-2025-04-14", 1_000_000, 500_000)
    assert abs(cost - 6.0) < 1e-9 and note is None
    cost, note = call_cost("qwen2.5-vl", 1000, 1000)
    assert cost == 0.0 and "qwen2.5-vl" in note
