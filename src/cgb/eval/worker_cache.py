"""What one worker process keeps between tasks: manifests, scenes, memory stores, renderers.

Its own module so that the task function, the runner and the report views
(maps, gallery) can share it without importing one another.
"""

from __future__ import annotations

import json
from collections import OrderedDict
from pathlib import Path
from typing import Any

from cgb.geometry import Intrinsics


class _LRU(OrderedDict):
    """Tiny LRU dict; ``on_evict`` releases what falls out (renderers hold GL memory)."""

    def __init__(self, size: int, on_evict: Any = None) -> None:
        super().__init__()
        self.size, self.on_evict = size, on_evict

    def get_or(self, key: Any, make: Any) -> Any:
        if key in self:
            self.move_to_end(key)
            return self[key]
        value = self[key] = make()
        while len(self) > self.size:
            _, old = self.popitem(last=False)
            if self.on_evict is not None:
                self.on_evict(old)
        return value


def _release(renderer: Any) -> None:
    release = getattr(renderer, "release", None)
    if release is not None:
        release()


class WorkerCache:
    """What one process keeps between tasks: manifests, scenes, memory stores, renderers."""

    def __init__(self, scenes: int = 3, renderers: int = 1, stores: int = 16) -> None:
        self.manifests: dict[str, dict[str, Any]] = {}
        self.scenes = _LRU(scenes)
        self.stores = _LRU(stores)
        self.renderers = _LRU(renderers, _release)

    def scene_root(self, bench: str) -> Path:
        """The scene root named by ``BENCH/manifest.json`` (key ``root``; relative to BENCH)."""
        if bench not in self.manifests:
            path = Path(bench) / "manifest.json"
            try:
                self.manifests[bench] = json.loads(path.read_text())
            except FileNotFoundError:
                raise FileNotFoundError(f"{path}: benchmark manifest not found") from None
            except json.JSONDecodeError as e:
                raise ValueError(f"{path}: invalid JSON ({e.msg})") from None
        m = self.manifests[bench]
        if "root" not in m:
            raise ValueError(f"{Path(bench) / 'manifest.json'}: missing field 'root' (scene root)")
        root = Path(m["root"])
        return root if root.is_absolute() else (Path(bench) / root)

    def scene(self, root: Path, scene_id: str) -> Any:
        """The ``SceneHistory`` of ``scene_id`` (only that scene is read when the reader allows)."""
        return self.scenes.get_or((str(root), scene_id), lambda: load_scene(root, scene_id))

    def store(self, bench: str, scan_id: str, required: bool = True) -> Any:
        """``MemoryStore`` of ``BENCH/memory/<scan_id>`` (None when absent and not required)."""
        d = Path(bench) / "memory" / scan_id
        if not d.is_dir():
            if required:
                raise FileNotFoundError(f"{d}: no memory frames for scan {scan_id!r}")
            return None
        from cgb.benchmark.memory import MemoryStore

        return self.stores.get_or(str(d), lambda: MemoryStore(d))

    def renderer(self, scan: Any, intrinsics: Intrinsics) -> Any:
        from cgb.render import Renderer

        key = (scan.id, intrinsics)
        return self.renderers.get_or(key, lambda: Renderer(scan, intrinsics))


def load_scene(root: Path, scene_id: str) -> Any:
    """Read one scene (its reference scan and rescans) from a 3RScan-layout root."""
    from cgb.scenes.rscan.reader import load_scene as _load_scene

    return _load_scene(root, scene_id)
