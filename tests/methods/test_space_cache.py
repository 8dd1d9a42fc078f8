"""A free-space map is computed once per stored memory and shared safely between episodes."""

from __future__ import annotations

import numpy as np
import pytest

from cgb.env.memory_view import MemoryView
from cgb.geometry import pose_from_yaw_pitch
from cgb.methods import space as space_mod
from cgb.methods.space import FreeSpace
from tests.methods.fakes import flat_frame


class _Store:
    """A memory store stand-in: frames looking outward from the room centre at a 2 m wall."""

    scan_id = "s-prev"

    def __init__(self, n: int = 8) -> None:
        self.frames = [flat_frame(pose_from_yaw_pitch(np.array([0.0, 0.0, 1.2]), 2 * np.pi * i / n, -0.3),
                                  i, self.scan_id) for i in range(n)]
        self.poses = [f.pose for f in self.frames]
        self.frame_ids = list(range(n))
        self.intrinsics = self.frames[0].intrinsics

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, i: int):
        return self.frames[i]


_REAL = FreeSpace.from_frames.__func__


def _count_builds(monkeypatch, delay: float = 0.0) -> list[int]:
    """Count ``FreeSpace.from_frames`` calls (each taking ``delay`` s more); returns the list."""
    import time

    calls: list[int] = []

    def counting(cls, frames, **kw):
        calls.append(1)
        time.sleep(delay)
        return _REAL(cls, frames, **kw)

    monkeypatch.setattr(FreeSpace, "from_frames", classmethod(counting))
    return calls


def test_views_of_one_store_share_a_token_others_do_not():
    a, b = _Store(), _Store()
    assert MemoryView(a).token is MemoryView(a).token
    assert MemoryView(a).token is not MemoryView(b).token
    assert "s-prev" not in repr(MemoryView(a).token)


def test_map_is_computed_once_per_memory_and_equals_the_direct_one(monkeypatch):
    store = _Store()
    calls = _count_builds(monkeypatch)
    first = FreeSpace.of_memory(MemoryView(store))
    second = FreeSpace.of_memory(MemoryView(store))
    assert len(calls) == 1
    direct = _REAL(FreeSpace, list(MemoryView(store)))
    for m in (first, second):
        assert np.array_equal(m.lo, direct.lo) and np.array_equal(m.hi, direct.hi)
        assert np.array_equal(m.occupied, direct.occupied) and m.floor_z == direct.floor_z
    FreeSpace.of_memory(MemoryView(store), cell=0.5)  # other parameters: another map
    assert len(calls) == 2


def test_an_episode_cannot_alter_the_next_episodes_map():
    store = _Store()
    mine = FreeSpace.of_memory(MemoryView(store))
    mine.occupied[:] = True
    mine.lo += 1.0
    theirs = FreeSpace.of_memory(MemoryView(store))
    assert not theirs.occupied.all() and not np.array_equal(theirs.lo, mine.lo)


def test_a_memory_without_token_is_computed_directly():
    frames = _Store().frames
    before = len(space_mod._MAPS)
    a, b = FreeSpace.of_memory(frames), FreeSpace.of_memory(frames)
    assert a is not b and np.array_equal(a.occupied, b.occupied)
    assert len(space_mod._MAPS) == before  # nothing cached without a token


@pytest.mark.parametrize("method", ["mcg", "cag"])
def test_episodes_on_one_memory_share_its_map_in_a_run(tiny_bench, tmp_path, monkeypatch, method):
    """The agents hand the stored memory's view (with its token) to ``of_memory``, not a list copy."""
    from cgb.benchmark.samples import read_samples
    from cgb.perception.factory import PerceptionConfig
    from cgb.run.runner import RunConfig, run

    samples = read_samples(tiny_bench / "samples.jsonl")
    scans = {s.previous_scan for s in samples}
    ids = [s.sample_id for s in samples][:8]
    assert len(ids) > len({s.previous_scan for s in samples[:8]})  # some memory serves two episodes
    calls = _count_builds(monkeypatch)
    cfg = RunConfig(bench=tiny_bench, out=tmp_path / method, method=method,
                    perception=PerceptionConfig(noise="none"), workers=0, samples=ids)
    assert run(cfg, progress=False).failed == 0
    assert len(calls) <= len(scans)


def test_episodes_starting_together_compute_the_map_once(monkeypatch):
    import threading

    store = _Store()
    calls = _count_builds(monkeypatch, delay=0.05)  # every thread asks while it runs
    start, maps = threading.Barrier(8), []

    def episode():
        start.wait()
        maps.append(FreeSpace.of_memory(MemoryView(store)))

    threads = [threading.Thread(target=episode) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(calls) == 1 and len(maps) == 8
    assert len({id(m) for m in maps}) == 8 and all(np.array_equal(m.occupied, maps[0].occupied) for m in maps)
