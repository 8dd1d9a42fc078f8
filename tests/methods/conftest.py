"""A tiny built benchmark (2 synthetic scenes, 96x72 memory) shared by end-to-end method tests."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def tiny_bench(tmp_path_factory):
    from cgb.benchmark.build import build_benchmark
    from cgb.geometry import Intrinsics
    from cgb.scenes.synthetic.generator import generate_root

    base = tmp_path_factory.mktemp("tiny_bench")
    generate_root(base / "root", 2, 3)
    bench = base / "bench"
    build_benchmark(base / "root", bench, per_relation=2, progress=False,
                    intrinsics=Intrinsics.scannet().scaled(96, 72))
    return bench
