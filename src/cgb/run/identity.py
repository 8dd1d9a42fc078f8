"""What a run's results depend on beyond its config: the benchmark, the method's code, cgb's code.

A run folder holds the results of one identity: the benchmark's hash
(``cgb.run.provenance.bench_hash``), the method's version (``method_version``:
a digest of the source file that defines a user's ``file.py:Class`` /
``module:Class``, cgb's own code version for the built-in methods) and the code
version of cgb (``code_version``: its release refuses, its git commit is only
recorded, in ``code_versions`` and in every row). ``check_identity`` compares
the identity recorded in a run folder's ``config.json`` with a new run's and
raises ``MixedRun`` (one line naming both) when they differ, unless the run
allows mixing (``--allow-mixed``); then ``mixed_history`` keeps the earlier
identities in ``config.json``. Every row carries its own identity
(``row_identity``: benchmark hash, method version, code version, package
versions, whether mixing was allowed), so rows of a mixed folder can always be
told apart.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import inspect
import subprocess
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from cgb.methods.factory import resolve_method_class
from cgb.version import PACKAGE_DIR, __version__

IDENTITY_KEYS = ("bench_hash", "method_version", "code_version")
"""The fields of ``config.json`` a resumed run must match (or be given ``--allow-mixed``)."""

PACKAGES = ("cgb", "numpy", "openai", "torch", "transformers")
"""Distributions whose versions every row records (those installed)."""


class MixedRun(ValueError):
    """A run folder holds results of another benchmark, method version or code version."""

    def __init__(self, message: str, differences: Sequence[str] = ()) -> None:
        super().__init__(message)
        self.differences = list(differences)
        """One phrase per difference (``differences``)."""


def _digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()[:12]


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """Package version plus the git commit of the source tree when there is one (once per process:
    the code it names is the code this process imported). Also ``cgb.run.runner.code_version``."""
    try:
        sha = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=PACKAGE_DIR,
            capture_output=True, text=True, timeout=5,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        sha = ""
    return f"{__version__}+{sha}" if sha else __version__


def _release(version: object) -> str:
    """The package version of a code version (``0.1.0+abc1234`` -> ``0.1.0``)."""
    return str(version or "").split("+", 1)[0]


def method_version(spec: str) -> str:
    """The version of a method's code: ``cgb <package version>`` for a method defined in cgb,
    ``sha256:<12 hex> <file>`` of the file that defines a user's class (its source text when
    it has no file, e.g. a class of a notebook), ``unknown`` when neither can be read."""
    try:
        cls = resolve_method_class(spec)
    except Exception:  # preflight reports a method that cannot load; the samples fail with the reason
        return "unknown"
    module = sys.modules.get(getattr(cls, "__module__", ""), None)
    file = getattr(module, "__file__", None)
    if file and Path(file).is_file():
        path = Path(file).resolve()
        if path.is_relative_to(PACKAGE_DIR):
            return f"cgb {__version__}"
        return f"sha256:{_digest(path.read_bytes())} {path.name}"
    try:
        return f"sha256:{_digest(inspect.getsource(cls).encode())} (source of {cls.__qualname__})"
    except (OSError, TypeError):
        return "unknown"


@functools.lru_cache(maxsize=1)
def package_versions() -> dict[str, str]:
    """Installed versions of ``PACKAGES`` (name -> version; those not installed are left out)."""
    out = {}
    for name in PACKAGES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            pass
    return out


def run_identity(spec: str) -> dict[str, Any]:
    """The identity fields of a new run of method ``spec`` (the benchmark hash is provenance's)."""
    return {"method_version": method_version(spec), "code_version": code_version(),
            "packages": package_versions()}


def row_identity(task_identity: Mapping[str, Any]) -> dict[str, Any]:
    """The identity columns of a row: the run's (benchmark hash, method version, --allow-mixed)
    and this process's code and package versions."""
    return {"bench_hash": task_identity.get("bench_hash"), "method_version": task_identity.get("method_version"),
            "allow_mixed": bool(task_identity.get("allow_mixed")), "code_version": code_version(),
            "packages": package_versions()}


def differences(old: Mapping[str, Any], new: Mapping[str, Any]) -> list[str]:
    """What differs between two identities, one phrase each ("old ..., new ...")."""
    out = []
    if old.get("bench_hash") and new.get("bench_hash") and old["bench_hash"] != new["bench_hash"]:
        out.append(f"benchmark {old.get('bench', '?')} (hash {old['bench_hash']}), "
                   f"now {new.get('bench', '?')} (hash {new['bench_hash']})")
    # Another release of cgb refuses; another commit of the same release (a developer's checkout)
    # does not: its rows record their code version, and reports say when a run holds several.
    code_changed = bool(old.get("code_version")) and \
        _release(old.get("code_version")) != _release(new.get("code_version"))
    ov, nv = old.get("method_version"), new.get("method_version")
    if ov and nv and ov != nv and not (code_changed and str(ov).startswith("cgb ") and str(nv).startswith("cgb ")):
        out.append(f"method {new.get('method', '?')} {ov}, now {nv}")
    if code_changed:
        out.append(f"code version {old['code_version']}, now {new.get('code_version')}")
    return out


def code_history(old: Mapping[str, Any], new: Mapping[str, Any]) -> list[str]:
    """``config.json``'s ``code_versions``: every code version (commits of one release) that wrote rows."""
    seen = [str(v) for v in old.get("code_versions") or [old.get("code_version")] if v]
    now = str(new.get("code_version") or "")
    return seen + [now] if now and now not in seen else seen


def check_identity(path: Path, old: Mapping[str, Any], new: Mapping[str, Any], allow_mixed: bool) -> list[str]:
    """Refuse (``MixedRun``, one line naming both) a run whose identity differs from the folder's,
    unless ``allow_mixed``; returns the differences (empty when the identities agree)."""
    diff = differences(old, new)
    if diff and not allow_mixed:
        raise MixedRun(f"{path}: the run folder holds results of another {'; '.join(diff)}; "
                       "use another --out, or --allow-mixed to add to it anyway (recorded in config.json "
                       "and in every row)", diff)
    return diff


def mixed_history(old: Mapping[str, Any], diff: Sequence[str]) -> list[dict[str, Any]]:
    """``config.json``'s ``mixed`` list: the earlier identities a folder holds rows of (--allow-mixed)."""
    history = [dict(h) for h in old.get("mixed") or [] if isinstance(h, dict)]
    if diff:
        history.append({**{k: old.get(k) for k in ("bench", *IDENTITY_KEYS)},
                        "until": old.get("written_at"), "differences": list(diff)})
    return history


def mixed_rows(rows: Sequence[Mapping[str, Any]]) -> str | None:
    """A phrase when the rows of a run come from several identities (``--allow-mixed``), else None."""
    parts = []
    for key, what in (("bench_hash", "benchmarks"), ("method_version", "method versions"),
                      ("code_version", "code versions")):
        values = sorted({str(r[key]) for r in rows if r.get(key)})
        if len(values) > 1:
            parts.append(f"{len(values)} {what} ({', '.join(values)})")
    if not parts:
        return None
    allowed = any(r.get("allow_mixed") for r in rows)
    return f"rows of {', '.join(parts)}{' (--allow-mixed)' if allowed else ''}"
