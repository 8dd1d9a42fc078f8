"""Checks before the first sample: a run that cannot work says so at once, in one line.

``check_run`` looks at everything a run needs that can be checked without
running a sample: the method (resolvable, constructible with the run's
perception and options, with a ``name`` and ``run``), the perception
(backends importable and constructible, an API key for api.openai.com, model
folders that exist, one cheap request to a named server), and the benchmark
(manifest, scene root, and for every selected sample a memory folder whose
index, intrinsics, manifest entry and images agree). Each problem is a
``PreflightError`` whose message names the flag, file or field.

``failure_summary`` and ``failure_line`` describe failed rows during and
after a run: the error kind (exception type), where it was raised, and the
message.
"""

from __future__ import annotations

import json
import os
import re
import urllib.error
import urllib.request
from collections import Counter
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from cgb.benchmark.manifest import ManifestError, read_manifest, scene_root
from cgb.env.sealed import seal_perception
from cgb.loading import LoadError, load_object
from cgb.memory.index import MemoryStoreError, frame_path, read_index
from cgb.methods.factory import MethodError, make_method
from cgb.perception.config import DEFAULT_OPENAI_MODEL, split_spec

SERVER_TIMEOUT_S = 10.0
"""Seconds the one request to a named VLM server may take."""


class PreflightError(ValueError):
    """A configuration that cannot run; the message is one line naming what is wrong."""


# -- method and perception --------------------------------------------------------


def check_method(name: str, options: dict[str, Any], perception: Any) -> str:
    """Build the method once as a worker would; returns its ``name``."""
    try:
        method = make_method(name, seal_perception(perception), dict(options))
    except MethodError as e:
        raise PreflightError(f"--method: {e}") from None
    except Exception as e:  # a constructor that fails here fails in every worker
        raise PreflightError(f"--method {name}: constructing it failed: {type(e).__name__}: {e}") from None
    label = getattr(method, "name", None)
    if not isinstance(label, str) or not label.strip():
        raise PreflightError(f"--method {name}: its 'name' must be a non-empty string, got {label!r}")
    return label


def build_test_perception(cfg: Any, factory: str) -> Any:
    """The run's perception built once in this process (oracle parts with an empty label map)."""
    try:
        make = load_object(factory)
    except LoadError as e:
        raise PreflightError(f"--perception-factory {factory}: {e}") from None
    try:
        return make(cfg, labels={}, seed=0)
    except Exception as e:
        raise PreflightError(f"perception: {type(e).__name__}: {e}") from None


def looks_like_path(text: str) -> bool:
    """A model argument meant as a folder (not a hub id such as ``org/name``)."""
    return text.startswith(("/", "./", "../", "~")) or text.count("/") > 1


def check_model_folder(flag: str, arg: str) -> None:
    """A local model folder exists and holds a ``config.json`` (hub ids are left to the loader)."""
    path = Path(arg).expanduser()
    if path.exists():
        if not (path / "config.json").is_file():
            raise PreflightError(f"{flag}: {path} has no config.json (not a transformers model folder)")
    elif looks_like_path(arg):
        raise PreflightError(f"{flag}: model folder {path} not found")


def check_server(base_url: str, model: str, key: str | None) -> None:
    """One GET of ``BASE/models``: the server answers, and serves ``model`` when it lists models."""
    url = base_url.rstrip("/") + "/models"
    req = urllib.request.Request(url, headers={"Authorization": f"Bearer {key or 'not-needed'}"})
    try:
        with urllib.request.urlopen(req, timeout=SERVER_TIMEOUT_S) as resp:  # noqa: S310 - user's URL
            body = resp.read(1_000_000)
    except urllib.error.HTTPError as e:
        if e.code in (401, 403):
            raise PreflightError(f"--base-url {base_url}: the server refused the API key (HTTP {e.code})") from None
        return  # reachable; it just does not list models (404/405/501 from many proxies)
    except (urllib.error.URLError, OSError, ValueError) as e:
        reason = getattr(e, "reason", e)
        raise PreflightError(f"--base-url {base_url}: server not reachable ({reason})") from None
    try:
        ids = [str(m.get("id")) for m in json.loads(body).get("data", [])]
    except (ValueError, AttributeError):
        return
    if ids and model not in ids:
        raise PreflightError(
            f"--vlm openai:{model}: the server at {base_url} does not serve it (it serves: {', '.join(ids[:8])})"
        )


def check_perception(cfg: Any, environ: Mapping[str, str] | None = None) -> None:
    """Keys, servers and model folders of a ``PerceptionConfig`` (None = the default oracle)."""
    if cfg is None:
        return
    environ = os.environ if environ is None else environ
    vlm, arg = split_spec(cfg.vlm)
    if vlm == "openai":
        model = arg or DEFAULT_OPENAI_MODEL
        key = environ.get("OPENAI_API_KEY", "").strip() or None
        if cfg.base_url is None and key is None:
            raise PreflightError(f"--vlm openai:{model}: no API key; set the environment variable OPENAI_API_KEY")
        if cfg.base_url is not None:
            check_server(cfg.base_url, model, key)
    for flag, spec in (("--detector", cfg.detector), ("--segmenter", cfg.segmenter)):
        name, arg = split_spec(spec)
        if name != "oracle" and arg is not None:
            check_model_folder(f"{flag} {spec}", arg)


# -- benchmark ------------------------------------------------------------------


def _read_json(path: Path, what: str) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise PreflightError(f"{path}: {what} not found") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise PreflightError(f"{path}: unreadable {what} ({e})") from None
    if not isinstance(data, dict):
        raise PreflightError(f"{path}: {what} must be a JSON object")
    return data


def _image_size(path: Path) -> tuple[int, int]:
    from PIL import Image

    try:
        with Image.open(path) as im:
            return im.size
    except FileNotFoundError:
        raise PreflightError(f"{path}: missing file") from None
    except OSError as e:
        raise PreflightError(f"{path}: unreadable image ({e})") from None


def check_memory_folder(folder: Path, size: tuple[int, int] | None) -> int:
    """index.json, intrinsics.txt, the first frame's images and the frames on disk agree with each other
    and ``size``; returns the number of frames."""
    if not folder.is_dir():
        raise PreflightError(f"{folder}: memory folder missing (the build did not render this scan)")
    try:
        index = read_index(folder)
    except MemoryStoreError as e:
        raise PreflightError(str(e)) from None
    if not index.frame_ids:
        raise PreflightError(f"{folder / 'index.json'}: field 'frame_ids' is empty")
    k = _read_json(folder / "intrinsics.txt", "memory intrinsics")
    try:
        kw, kh = int(k["width"]), int(k["height"])
    except (KeyError, TypeError, ValueError):
        raise PreflightError(f"{folder / 'intrinsics.txt'}: fields 'width'/'height' missing or not integers") from None
    if (index.intrinsics.width, index.intrinsics.height) != (kw, kh):
        raise PreflightError(f"{folder / 'index.json'}: field 'intrinsics' is "
                             f"{index.intrinsics.width}x{index.intrinsics.height}, intrinsics.txt says {kw}x{kh}")
    if size is not None and (kw, kh) != size:
        raise PreflightError(
            f"{folder / 'intrinsics.txt'}: {kw}x{kh}, but manifest.json field 'memory' says {size[0]}x{size[1]}"
        )
    for suffix in ("color.jpg", "depth.png"):
        p = frame_path(folder, index.frame_ids[0], suffix)
        got = _image_size(p)
        if got != (kw, kh):
            raise PreflightError(f"{p}: image is {got[0]}x{got[1]}, but intrinsics.txt says {kw}x{kh}")
    check_frame_counts(folder, index.frame_ids)
    return index.count


FRAME_FILES = ("color.jpg", "depth.png", "instance.png", "pose.txt")
"""The files of one memory frame (``cgb.memory.index``)."""
_FRAME_FILE = re.compile(r"^frame-(\d+)\.(color\.jpg|depth\.png|instance\.png|pose\.txt)$")


def check_frame_counts(folder: Path, frame_ids: tuple[int, ...]) -> None:
    """``index.json`` lists exactly the frames the folder holds, each with its four files (one listing)."""
    on_disk: dict[int, set[str]] = {}
    try:
        names = os.listdir(folder)
    except OSError as e:
        raise PreflightError(f"{folder}: cannot list the memory folder ({e.strerror or e})") from None
    for name in names:
        m = _FRAME_FILE.match(name)
        if m:
            on_disk.setdefault(int(m.group(1)), set()).add(m.group(2))
    listed = set(frame_ids)
    index = folder / "index.json"
    for fid in frame_ids:
        lack = [s for s in FRAME_FILES if s not in on_disk.get(fid, ())]
        if lack:
            raise PreflightError(f"{index}: field 'frame_ids' lists frame {fid}, but "
                                 f"{folder / f'frame-{fid:06d}.{lack[0]}'} does not exist")
    unlisted = sorted(set(on_disk) - listed)
    if unlisted:
        raise PreflightError(f"{index}: field 'frame_ids' lists {len(listed)} frames, but the folder holds "
                             f"{len(listed) + len(unlisted)} (not listed: frame {unlisted[0]}"
                             + (f" and {len(unlisted) - 1} more" if len(unlisted) > 1 else "")
                             + "); the index is damaged or the folder holds frames of another build")


def check_benchmark(bench: Path, samples: Iterable[Any]) -> None:
    """The manifest, the scene root, and the memory of every sample's previous scan."""
    bench = Path(bench)
    path = bench / "manifest.json"
    try:
        manifest = read_manifest(bench)
        root = scene_root(bench, manifest)
    except (FileNotFoundError, ManifestError) as e:
        raise PreflightError(str(e)) from None
    if not root.is_dir():
        raise PreflightError(f"{path}: field 'root': scene root {root} not found")
    mem = manifest.get("memory") or {}
    size = (mem["width"], mem["height"]) if "width" in mem and "height" in mem else None
    mem_dir = bench / str(mem.get("dir") or "memory")
    frames = mem.get("frames") or {}
    for scan in sorted({s.previous_scan for s in samples}):
        count = check_memory_folder(mem_dir / scan, size)
        if scan in frames and frames[scan] != count:
            raise PreflightError(f"{mem_dir / scan / 'index.json'}: lists {count} frames, but {path} field "
                                 f"'memory.frames.{scan}' says {frames[scan]}")


def check_run(cfg: Any, samples: list[Any], *, environ: Mapping[str, str] | None = None) -> str:
    """All of the above for a ``RunConfig`` and its selected samples; returns the method's name."""
    check_perception(cfg.perception, environ)
    perception = build_test_perception(cfg.perception, cfg.perception_factory)
    label = check_method(cfg.method, cfg.method_options, perception)
    check_benchmark(Path(cfg.bench), samples)
    return label


# -- failures during a run --------------------------------------------------------

_FILE_LINE = re.compile(r'File "([^"]+)", line (\d+), in (\S+)')


def failure_kind(row: Mapping[str, Any]) -> str:
    """The exception type of a failed row (``RuntimeError``), from its ``error`` text."""
    error = str(row.get("error") or "")
    head = error.split(":", 1)[0].strip()
    return head if head.isidentifier() else "error"


def failure_where(row: Mapping[str, Any]) -> str:
    """Where a failed row's exception was raised: ``cgb.perception.openai_vlm:ask`` or ``file.py:12``."""
    frames = _FILE_LINE.findall(str(row.get("traceback") or ""))
    if not frames:
        return "?"
    file, line, func = frames[-1]
    parts = Path(file).with_suffix("").parts
    if "cgb" in parts:
        return ".".join(parts[len(parts) - 1 - parts[::-1].index("cgb"):]) + f":{func}"
    return f"{Path(file).name}:{line}"


def failure_line(row: Mapping[str, Any]) -> str:
    """One line for a failed sample: id, where, message."""
    error = " ".join(str(row.get("error") or "unknown error").split())
    return f"sample {row.get('sample_id', '?')} failed in {failure_where(row)}: {error[:300]}"


def failure_summary(rows: Iterable[Mapping[str, Any]]) -> Counter[str]:
    """Failed rows counted by error kind."""
    return Counter(failure_kind(r) for r in rows if r.get("status") != "ok")
