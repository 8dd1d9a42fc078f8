"""What one worker process keeps between tasks: manifests, scenes, memory stores, renderers.

Its own module so that the task function, the runner and the report views
(maps, gallery) can share it without importing one another.

Thread-safe: a worker runs several episodes at once (``--concurrency``). Each
entry is built once even when several threads ask for it together, and a
renderer that falls out of the LRU is released only when no episode holds it
(``renderer_lease``).
"""

from __future__ import annotations

import threading
import weakref
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from cgb.benchmark.manifest import read_manifest, scene_root
from cgb.geometry import Intrinsics
from cgb.memory.reader import MemoryStore
from cgb.once import OnceLRU
from cgb.render import Renderer
from cgb.scenes.rscan.reader import load_scene as _load_scene

MAX_RENDERERS = 3
"""Most renderers one process keeps for episodes in flight (each holds a scene's mesh on the GPU)."""


def _release(renderer: Any) -> None:
    release = getattr(renderer, "release", None)
    if release is not None:
        release()


class WorkerCache:
    """What one process keeps between tasks: manifests, scenes, memory stores, renderers."""

    def __init__(self, scenes: int = 3, renderers: int = 1, stores: int = 16) -> None:
        self.manifests: dict[str, dict[str, Any]] = {}
        self.scenes = OnceLRU(scenes)
        self.stores = OnceLRU(stores)
        self.renderers = OnceLRU(renderers, self._retire)
        self._uses: dict[int, int] = {}  # id(renderer) -> episodes holding it
        self._retired: dict[int, Any] = {}  # evicted while held: released by the last holder
        self._released: weakref.WeakSet = weakref.WeakSet()
        self._use_lock = threading.Lock()

    def fit(self, concurrency: int) -> None:
        """Room for the scenes and renderers of ``concurrency`` episodes in flight.

        Episodes in flight are on a few scenes at once (tasks come grouped by scene);
        with room for one renderer, each alternation would build a renderer again
        (scene mesh upload, framebuffers) for every episode. Never shrinks.
        """
        with self.renderers._lock:
            self.renderers.size = max(self.renderers.size, min(concurrency, MAX_RENDERERS))
        with self.scenes._lock:
            self.scenes.size = max(self.scenes.size, min(concurrency + 1, MAX_RENDERERS + 1))

    def scene_root(self, bench: str) -> Path:
        """The scene root named by ``BENCH/manifest.json`` (key ``root``; relative to BENCH)."""
        if bench not in self.manifests:
            self.manifests[bench] = read_manifest(bench)
        return scene_root(bench, self.manifests[bench])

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

        return self.stores.get_or(str(d), lambda: MemoryStore(d))

    def renderer(self, scan: Any, intrinsics: Intrinsics) -> Any:
        key = (scan.id, intrinsics)
        return self.renderers.get_or(key, lambda: Renderer(scan, intrinsics))

    @contextmanager
    def renderer_lease(self) -> Iterator[Any]:
        """``get(scan, intrinsics)`` for one episode: what it hands out stays usable until the block ends."""
        held: list[Any] = []

        def get(scan: Any, intrinsics: Intrinsics) -> Any:
            while True:
                r = self.renderer(scan, intrinsics)
                with self._use_lock:
                    if id(r) not in self._retired and r not in self._released:
                        self._uses[id(r)] = self._uses.get(id(r), 0) + 1
                        held.append(r)
                        return r
                # evicted (or released) between the lookup and the lease: look up again

        try:
            yield get
        finally:
            for r in held:
                with self._use_lock:
                    n = self._uses[id(r)] = self._uses[id(r)] - 1
                    last = n == 0 and self._retired.pop(id(r), None) is not None
                    if n == 0:
                        del self._uses[id(r)]
                if last:
                    _release(r)

    def _retire(self, renderer: Any) -> None:
        with self._use_lock:
            if self._uses.get(id(renderer), 0) > 0:
                self._retired[id(renderer)] = renderer
                return
            self._released.add(renderer)
        _release(renderer)


def load_scene(root: Path, scene_id: str) -> Any:
    """Read one scene (its reference scan and rescans) from a 3RScan-layout root."""
    return _load_scene(root, scene_id)
