"""One real ``cgb build`` per test process (a 1-scene synthetic root, 4 samples, 64x48 memory), copied per test.

``built_bench(dst)`` returns ``dst/bench``: a copy of the build (with its
``digests.json``) whose ``root`` resolves to the shared scene root through a
symlink ``dst/root``, so a test may damage its copy freely. The first call
builds (about 6 s); later calls copy about 900 files.
"""

from __future__ import annotations

import atexit
import shutil
import tempfile
import threading
from pathlib import Path

_LOCK = threading.Lock()
_CACHE: dict[str, Path] = {}


def _build() -> Path:
    from cgb.benchmark.build import build_benchmark
    from cgb.geometry import Intrinsics
    from cgb.scenes.synthetic.generator import generate_root

    base = Path(tempfile.mkdtemp(prefix="cgb-small-build-"))
    atexit.register(shutil.rmtree, base, True)
    generate_root(base / "root", 1, seed=0)
    build_benchmark(base / "root", base / "bench", n_samples=4, seed=5,
                    intrinsics=Intrinsics.scannet().scaled(64, 48), progress=False, workers=1)
    return base


def cached_build() -> Path:
    """The folder holding ``root/`` and ``bench/`` of this process's build (built on first use)."""
    with _LOCK:
        if "base" not in _CACHE:
            _CACHE["base"] = _build()
        return _CACHE["base"]


def built_bench(dst: Path, *, copy_root: bool = False) -> Path:
    """A private copy of the small build at ``dst/bench``; ``dst/root`` links to the shared scene root, or
    with ``copy_root`` is a copy of it (then the layout is the build's own: a rebuild resumes)."""
    base = cached_build()
    dst.mkdir(parents=True, exist_ok=True)
    if copy_root:
        shutil.copytree(base / "root", dst / "root")
    elif not (dst / "root").exists():
        (dst / "root").symlink_to(base / "root", target_is_directory=True)
    shutil.copytree(base / "bench", dst / "bench")
    return dst / "bench"
