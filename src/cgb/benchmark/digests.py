"""Digests of the files that define a benchmark: written at build time, checked by ``cgb verify``.

``BENCH/digests.json`` lists every defining file (the top-level files
``DEFINING_TOP`` that exist and every file under ``memory/``: frames,
thumbnail stacks, ``thumbs.json``, ``index.json``, ``intrinsics.txt``) with
its size in bytes and SHA-256::

    {"format": 1, "algorithm": "sha256", "files": {"memory/<scan>/index.json": [812, "<hex>"], ...}}

``cgb build`` writes it just before ``manifest.json``, whose field
``digests`` records its SHA-256, the number of files and their bytes. The
benchmark's identity (``identity``) is a hash of that record, so it covers
every byte of the benchmark without reading them: a run start checks it
cheaply (``identity(check=True)``: ``digests.json`` against the manifest, the
top-level files re-hashed, every memory file's size against its record) and
``verify`` re-hashes everything, in parallel. A benchmark built before
digests existed gets the older identity (``manifest.json`` and
``samples.jsonl`` only), and says so.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cgb.benchmark.manifest import read_manifest
from cgb.scenes.errors import atomic_write

DIGESTS = "digests.json"
FORMAT = 1
DEFINING_TOP = ("build.json", "categories.tsv", "descriptions.csv", "samples.csv", "samples.jsonl")
"""Top-level files of a benchmark root that define it (``manifest.json`` holds the digests' own digest)."""
MEMORY_DIR = "memory"
LEGACY_FILES = ("manifest.json", "samples.jsonl")
"""What the identity of a benchmark without ``digests.json`` covers (the identity before digests)."""
_CHUNK = 1 << 20


class BenchmarkDamaged(ValueError):
    """A benchmark's files differ from the digests recorded when it was built (the message names one)."""


class DigestsUnreadable(ValueError):
    """A benchmark whose manifest or digests cannot be read (the message names the file and field)."""


def sha256_file(path: Path) -> str:
    """Hex SHA-256 of a file (read in 1 MB chunks; hashlib releases the GIL, so threads run in parallel)."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def defining_files(bench: Path) -> Iterator[str]:
    """Paths (relative to ``bench``, with ``/``) of the files that define the benchmark, sorted."""
    bench = Path(bench)
    found = [name for name in DEFINING_TOP if (bench / name).is_file()]
    mem = bench / MEMORY_DIR
    for dirpath, dirnames, filenames in os.walk(mem):
        dirnames.sort()
        rel = Path(dirpath).relative_to(bench).as_posix()
        found += [f"{rel}/{name}" for name in filenames]
    return iter(sorted(found))


def _hash_all(bench: Path, names: list[str], workers: int) -> dict[str, tuple[int, str] | OSError]:
    def one(name: str) -> tuple[int, str] | OSError:
        p = bench / name
        try:
            return p.stat().st_size, sha256_file(p)
        except OSError as e:
            return e

    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        return dict(zip(names, pool.map(one, names, chunksize=64), strict=True))


def default_workers() -> int:
    """Threads that hash: enough to keep the disk and every core busy."""
    return min(16, 2 * (os.cpu_count() or 1))


def write_digests(bench: str | Path, workers: int | None = None) -> dict[str, Any]:
    """Hash every defining file into ``BENCH/digests.json``; returns the record for the manifest."""
    bench = Path(bench)
    names = list(defining_files(bench))
    got = _hash_all(bench, names, workers or default_workers())
    files: dict[str, list] = {}
    for name, v in got.items():
        if isinstance(v, OSError):
            raise v
        files[name] = [v[0], v[1]]
    text = "{\n" + f'"format": {FORMAT},\n"algorithm": "sha256",\n"files": {{\n' + ",\n".join(
        f"{json.dumps(k)}: {json.dumps(v)}" for k, v in files.items()) + "\n}}\n"
    data = text.encode("utf-8")
    atomic_write(bench / DIGESTS, data)
    return {"file": DIGESTS, "sha256": hashlib.sha256(data).hexdigest(), "files": len(files),
            "bytes": sum(v[0] for v in files.values())}


# -- reading -----------------------------------------------------------------------


def manifest_record(bench: Path) -> dict[str, Any] | None:
    """The manifest's ``digests`` field (None: built before digests); ``DigestsUnreadable`` otherwise."""
    m = read_manifest(bench)
    rec = m.get("digests")
    if rec is None:
        return None
    path = Path(bench) / "manifest.json"
    if not isinstance(rec, dict) or not isinstance(rec.get("sha256"), str) or \
            not isinstance(rec.get("file", DIGESTS), str):
        raise DigestsUnreadable(f"{path}: field 'digests' must be an object with a 'sha256' string")
    return rec


def read_digests(bench: Path, record: dict[str, Any]) -> dict[str, tuple[int, str]]:
    """``digests.json`` as path -> (size, sha256), after checking its bytes against the manifest's record.

    ``BenchmarkDamaged`` when it is missing or differs from the record; ``DigestsUnreadable`` when it
    matches the record but cannot be parsed (a build bug, not damage).
    """
    path = Path(bench) / str(record.get("file") or DIGESTS)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise BenchmarkDamaged(f"{path}: missing (manifest.json field 'digests' records it)") from None
    except OSError as e:
        raise DigestsUnreadable(f"{path}: cannot read ({e.strerror or e})") from None
    got = hashlib.sha256(data).hexdigest()
    if got != record["sha256"]:
        raise BenchmarkDamaged(f"{path}: changed since the build (sha256 {got[:12]}..., manifest.json field "
                               f"'digests.sha256' says {record['sha256'][:12]}...)")
    try:
        d = json.loads(data)
        files = {str(k): (int(v[0]), str(v[1])) for k, v in d["files"].items()}
    except (ValueError, KeyError, TypeError, IndexError, AttributeError) as e:
        raise DigestsUnreadable(f"{path}: field 'files' unreadable ({type(e).__name__}: {e})") from None
    return files


# -- identity ---------------------------------------------------------------------


@dataclass(frozen=True)
class Identity:
    """What a benchmark's hash covers."""

    hash: str
    """12 hex digits ('' when the folder holds neither ``manifest.json`` nor ``samples.jsonl``)."""
    covers: str
    """``digests`` (every defining file) or ``legacy`` (``manifest.json`` and ``samples.jsonl`` only)."""
    note: str = ""
    """For a legacy benchmark: why it covers less, and what to do."""
    files: int = 0
    """Files covered (digests only)."""


LEGACY_NOTE = ("built before cgb recorded file digests: its hash covers manifest.json and samples.jsonl only, "
               "not its memory frames; rebuild it (cgb build) to get digests")


def _legacy_hash(bench: Path) -> str:
    h = hashlib.sha256()
    found = False
    for name in LEGACY_FILES:
        p = bench / name
        if p.is_file():
            found = True
            h.update(name.encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()[:12] if found else ""


def cheap_check(bench: Path, files: dict[str, tuple[int, str]]) -> None:
    """``BenchmarkDamaged`` naming the first file whose size (memory) or content (top level) changed."""
    hint = f"; `cgb verify {bench}` lists every difference"
    base = str(bench)
    for name, (size, digest) in files.items():
        p = os.path.join(base, name)  # strings, not Paths: a full benchmark lists ~10^6 files
        try:
            st = os.stat(p)
        except FileNotFoundError:
            raise BenchmarkDamaged(f"{p}: missing since the build{hint}") from None
        if st.st_size != size:
            raise BenchmarkDamaged(f"{p}: {st.st_size} bytes, {size} when built{hint}")
        if "/" not in name and sha256_file(Path(p)) != digest:
            raise BenchmarkDamaged(f"{p}: changed since the build (same size, other content){hint}")


def identity(bench: str | Path, *, check: bool = True) -> Identity:
    """The benchmark's identity; with ``check``, first the cheap check (``BenchmarkDamaged`` on a change)."""
    bench = Path(bench)
    if not (bench / "manifest.json").is_file():
        return Identity(_legacy_hash(bench), "legacy", LEGACY_NOTE)
    record = manifest_record(bench)
    if record is None:
        return Identity(_legacy_hash(bench), "legacy", LEGACY_NOTE)
    if check:
        cheap_check(bench, read_digests(bench, record))
    h = hashlib.sha256(b"cgb-benchmark-digests\0" + record["sha256"].encode()).hexdigest()[:12]
    return Identity(h, "digests", files=int(record.get("files") or 0))


# -- verify ---------------------------------------------------------------------


@dataclass
class Verification:
    """What ``verify`` found: one entry per damaged file, and what it read."""

    changed: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    extra: list[str] = field(default_factory=list)
    unreadable: list[str] = field(default_factory=list)
    lines: list[str] = field(default_factory=list)
    """One line per problem, in path order: ``changed memory/x/thumbs.color.npy: ...``."""
    files: int = 0
    bytes: int = 0
    seconds: float = 0.0

    @property
    def damaged(self) -> bool:
        return bool(self.changed or self.missing or self.extra)


def verify(bench: str | Path, workers: int | None = None) -> Verification:
    """Re-hash every file listed in ``digests.json`` and look for files it does not list.

    ``DigestsUnreadable`` when there is nothing to verify against (no manifest,
    a manifest without digests, an unparsable record); ``BenchmarkDamaged`` when
    ``digests.json`` itself is missing or changed.
    """
    t0 = time.perf_counter()
    bench = Path(bench)
    if not bench.is_dir():
        raise DigestsUnreadable(f"{bench}: not a folder")
    record = manifest_record(bench)
    if record is None:
        raise DigestsUnreadable(f"{bench / 'manifest.json'}: no field 'digests': {LEGACY_NOTE}")
    files = read_digests(bench, record)
    out = Verification()
    problems: dict[str, str] = {}
    got = _hash_all(bench, list(files), workers or default_workers())
    for name, v in got.items():
        size, digest = files[name]
        if isinstance(v, FileNotFoundError):
            out.missing.append(name)
            problems[name] = f"missing {name}"
        elif isinstance(v, OSError):
            out.unreadable.append(name)
            problems[name] = f"unreadable {name}: {v.strerror or v}"
        else:
            out.files += 1
            out.bytes += v[0]
            if v[0] != size:
                out.changed.append(name)
                problems[name] = f"changed {name}: {v[0]} bytes, {size} when built"
            elif v[1] != digest:
                out.changed.append(name)
                problems[name] = f"changed {name}: same size ({size} bytes), other content (sha256 {v[1][:12]}..., " \
                                 f"built {digest[:12]}...)"
    for name in defining_files(bench):
        if name not in files:
            out.extra.append(name)
            problems[name] = f"extra {name}: not in {DIGESTS} (not part of the benchmark as built)"
    out.lines = [problems[k] for k in sorted(problems)]
    out.seconds = time.perf_counter() - t0
    return out
