"""Building into an existing benchmark root: resume, refuse, or overwrite.

A build records what defines its output in ``OUT/build.json`` before it
writes anything else: the benchmark schema, the seed, the category table, the
scene root, the sample and description settings and the memory mode and
camera. A later build into the same folder compares its own settings with
that record (or, for roots built before ``build.json`` existed, with
``manifest.json``):

- same settings: the build resumes (finished frames are kept);
- different settings: it refuses with one message naming every difference,
  unless ``overwrite`` is set; then the affected parts are rebuilt completely
  (memory frames when the seed, root, memory mode or camera differ; the old
  manifest always, so an interrupted rebuild never looks finished).

Memory folders are also checked one by one (``cgb.memory.writer.folder_conflicts``)
against the frames the build is about to write: camera, image size, mode and pose.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

from cgb.geometry import Intrinsics
from cgb.scenes.errors import atomic_write, clean_stale_temps

BUILD_SETTINGS = "build.json"
MANIFEST = "manifest.json"
BENCHMARK_FILES = (BUILD_SETTINGS, MANIFEST, "descriptions.csv", "samples.jsonl", "memory")
"""Entries whose presence makes a folder a (possibly unfinished) benchmark root."""
NOT_DEFINING = frozenset({"workers"})
"""Config keys that change how a benchmark is built, not what it contains."""
MEMORY_KEYS = frozenset({"schema_version", "seed", "root", "memory"})
"""Settings whose change invalidates the memory frames (trajectories, scans, camera)."""
FLAGS = {
    "n_samples": "--samples", "per_relation": "--per-relation", "min_scenes_per_class": "--min-scenes",
    "seed": "--seed", "root": "scene root", "schema_version": "benchmark schema",
    "category_version": "--categories", "memory.mode": "--memory", "memory.size": "--memory-size",
    "memory.intrinsics": "memory camera intrinsics",
}


class BuildConflict(ValueError):
    """The output folder holds a benchmark built with other settings (the message names them)."""


def build_settings(*, schema_version: int, seed: int, category_version: str, root: str,
                   config: dict[str, Any], mode: str, intrinsics: Intrinsics) -> dict[str, Any]:
    """The record that defines a build's output (``config`` as requested; ``None`` = default)."""
    return {
        "schema_version": schema_version, "seed": seed, "category_version": category_version, "root": root,
        "config": {k: v for k, v in sorted(config.items()) if k not in NOT_DEFINING},
        "memory": {"mode": mode, "intrinsics": intrinsics.to_dict()},
    }


def _from_manifest(m: dict[str, Any]) -> dict[str, Any]:
    """The settings part of a ``manifest.json`` written before ``build.json`` existed."""
    mem = m.get("memory") or {}
    return {
        "schema_version": m.get("schema_version"), "seed": m.get("seed"),
        "category_version": m.get("category_version"), "root": m.get("root"),
        "config": {k: v for k, v in (m.get("config") or {}).items() if k not in NOT_DEFINING},
        "memory": {"mode": mem.get("mode"), "intrinsics": mem.get("intrinsics")},
        "_resolved": True,  # its min_scenes_per_class is the value used, not the one asked for
    }


def recorded_settings(out: Path) -> dict[str, Any] | None:
    """What ``out`` was built with, or None when it holds no record."""
    for name, convert in ((BUILD_SETTINGS, None), (MANIFEST, _from_manifest)):
        path = out / name
        if path.is_file():
            try:
                d = json.loads(path.read_text(encoding="utf-8"))
                if not isinstance(d, dict):
                    raise ValueError("not a JSON object")
            except (OSError, ValueError) as e:
                raise BuildConflict(f"{path}: unreadable ({e}); pass --overwrite to rebuild {out}") from None
            return convert(d) if convert else d
    return None


def _size(k: dict | None) -> str | None:
    return f"{k['width']}x{k['height']}" if isinstance(k, dict) and "width" in k and "height" in k else None


def _camera(k: dict | None) -> str:
    try:
        return " ".join(f"{n} {float(k[n]):.5g}" for n in ("fx", "fy", "cx", "cy"))
    except (KeyError, TypeError, ValueError):
        return _show(k)


def _show(v: Any) -> str:
    return "default" if v is None else json.dumps(v, sort_keys=True) if isinstance(v, (dict, list)) else str(v)


def differences(old: dict[str, Any], new: dict[str, Any]) -> list[tuple[str, str, str]]:
    """(setting, old value, new value) for every setting that differs."""
    out: list[tuple[str, str, str]] = []
    for key in ("schema_version", "seed", "category_version", "root"):
        if old.get(key) != new.get(key):
            out.append((key, _show(old.get(key)), _show(new.get(key))))
    oc, nc = old.get("config") or {}, new.get("config") or {}
    for key in sorted(set(oc) | set(nc)):
        if key == "min_scenes_per_class" and old.get("_resolved") and nc.get(key) is None:
            continue  # the manifest holds the resolved default; nothing asked for explicitly
        if oc.get(key) != nc.get(key):
            out.append((key, _show(oc.get(key)), _show(nc.get(key))))
    om, nm = old.get("memory") or {}, new.get("memory") or {}
    if om.get("mode") != nm.get("mode"):
        out.append(("memory.mode", _show(om.get("mode")), _show(nm.get("mode"))))
    ok, nk = om.get("intrinsics"), nm.get("intrinsics")
    if _size(ok) != _size(nk):
        out.append(("memory.size", _show(_size(ok)), _show(_size(nk))))
    elif ok != nk:
        out.append(("memory.intrinsics", _camera(ok), _camera(nk)))
    return out


def describe(diffs: list[tuple[str, str, str]]) -> str:
    """``--seed 5, not 0; --memory-size 324x242, not 1296x968``."""
    return "; ".join(f"{FLAGS.get(k, '--' + k.replace('_', '-'))} {a}, not {b}" for k, a, b in diffs)


def check_out(out: Path, settings: dict[str, Any], *, overwrite: bool = False) -> list[tuple[str, str, str]]:
    """The differences between ``out``'s benchmark and ``settings`` (nothing is written).

    Raises ``BuildConflict`` when there are any and not ``overwrite``, and when
    ``out`` is a file or a non-empty folder that holds no benchmark.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise BuildConflict(f"{out}: exists and is not a folder")
    if not out.is_dir():
        return []
    if any(out.iterdir()) and not any((out / n).exists() for n in BENCHMARK_FILES):
        raise BuildConflict(f"{out}: folder is not empty and holds no benchmark; build into a new or empty folder")
    old = recorded_settings(out)
    diffs = differences(old, settings) if old is not None else []
    if diffs and not overwrite:
        raise BuildConflict(f"{out} was built with other settings: {describe(diffs)}. Pass --overwrite to "
                            "rebuild it with the new ones, or build into another folder")
    return diffs


def start_build(out: Path, settings: dict[str, Any], diffs: list[tuple[str, str, str]]) -> None:
    """Clear what the overwritten ``diffs`` invalidate, then record ``settings`` in ``build.json``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    clean_stale_temps(out)  # what a killed build was writing
    if diffs:
        (out / MANIFEST).unlink(missing_ok=True)  # first: an interrupted rebuild must not look finished
        if {k.split(".")[0] for k, _, _ in diffs} & MEMORY_KEYS:
            shutil.rmtree(out / "memory", ignore_errors=True)
    atomic_write(out / BUILD_SETTINGS, json.dumps(settings, indent=2, sort_keys=True) + "\n")


def remove_orphans(mem_dir: Path, keep: set[str]) -> list[str]:
    """Delete memory folders of scans the finished build does not use; returns their names."""
    if not mem_dir.is_dir():
        return []
    gone = sorted(p.name for p in mem_dir.iterdir() if p.is_dir() and p.name not in keep)
    for name in gone:
        shutil.rmtree(mem_dir / name, ignore_errors=True)
    return gone
