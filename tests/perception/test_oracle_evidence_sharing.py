"""The oracle's evidence of one stored memory image is computed once for all episodes that see it."""

from __future__ import annotations

import gc
import math
import weakref

import numpy as np
import pytest

from cgb.env.memory_view import MemoryView
from cgb.env.preview import preview
from cgb.geometry import Intrinsics, pose_from_yaw_pitch
from cgb.lazyframe import content_key
from cgb.memory import reader as ms
from cgb.memory.reader import MemoryStore
from cgb.memory.writer import write_memory
from cgb.perception.oracle import evidence as ev_mod
from cgb.perception.oracle.evidence import frame_evidence
from cgb.render.testing import box_room

K = Intrinsics.scannet().scaled(96, 72)
N = 6


def _poses():
    return [pose_from_yaw_pitch((0.05 * i, -0.5, 1.4), math.radians(40 + 30 * i), -0.3) for i in range(N)]


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("mem")
    write_memory(box_room(), d, _poses(), K, progress=False)
    return d


@pytest.fixture
def computed(monkeypatch):
    """Counts evidence computations, from empty caches."""
    ms.PIXELS.clear()
    ev_mod._SHARED.clear()
    calls = []
    real = ev_mod._compute
    monkeypatch.setattr(ev_mod, "_compute", lambda f: calls.append(f.frame_id) or real(f))
    yield calls
    ev_mod._SHARED.clear()


def _numbers(ev):
    return {i: (s.pixels, s.bbox, s.centre, s.depth, s.truncation, s.occlusion, s.brightness, s.contrast)
            for i, s in ev.seen.items()}, ev.contact, ev.shape, ev.scan_id


def _direct(frame):
    """Evidence computed afresh (no sharing), for comparison."""
    return ev_mod._compute(frame)


@pytest.mark.parametrize("small", [True, False], ids=["preview", "full"])
def test_two_episodes_share_the_numbers_each_gets_its_own_surfaces(folder, computed, small):
    # Two episodes: two views, even two stores opened on the same folder.
    views = [MemoryView(MemoryStore(folder)), MemoryView(MemoryStore(folder))]
    frames = [[preview(v[i]) if small else v[i] for i in range(N)] for v in views]
    first = [frame_evidence(f) for f in frames[0]]
    second = [frame_evidence(f) for f in frames[1]]
    assert len(computed) == N  # once per stored image, not per episode
    assert all(content_key(a) == content_key(b) for a, b in zip(frames[0], frames[1], strict=True))
    for a, b, fa, fb in zip(first, second, frames[0], frames[1], strict=True):
        assert _numbers(a) == _numbers(b) == _numbers(_direct(fa))
        some = next(iter(b.seen))
        assert b.seen[some].surface is not a.seen[some].surface
        want = _direct(fb).seen[some].points
        assert np.array_equal(b.seen[some].points, want) and len(want)


def test_same_pixels_under_another_pose_share_numbers_not_points(folder, computed):
    store = MemoryStore(folder)
    frame = store[2]
    moved = frame.at(frame.frame_id, _poses()[4])
    a, b = frame_evidence(frame), frame_evidence(moved)
    assert len(computed) == 1 and _numbers(a) == _numbers(b)
    obj = max(a.seen, key=lambda i: a.seen[i].pixels)
    pa, pb = a.seen[obj].points, b.seen[obj].points
    assert len(pa) == len(pb) > 0 and not np.allclose(pa, pb)
    assert np.array_equal(pb, _direct(moved).seen[obj].points)


def test_other_memories_are_computed_for_themselves(folder, tmp_path, computed):
    other = tmp_path / "other"
    write_memory(box_room(), other, list(reversed(_poses())), K, progress=False)
    a, b = MemoryStore(folder)[0], MemoryStore(other)[0]
    assert content_key(a) != content_key(b)
    frame_evidence(a), frame_evidence(b)
    assert len(computed) == 2


def test_rendered_and_plain_frames_have_no_content_key(folder):
    from cgb.frame import Frame

    f = MemoryStore(folder)[0]
    plain = Frame(np.array(f.rgb), np.array(f.depth), f.pose, f.intrinsics, np.array(f.truth), 0, f.scan_id)
    assert content_key(plain) is None


def test_cached_evidence_keeps_no_frame_alive(folder, computed):
    view = MemoryView(MemoryStore(folder))
    frame = preview(view[1])
    ev = frame_evidence(frame)
    assert ev_mod._SHARED  # the numbers stay for the next episode
    seen = next(iter(ev.seen.values()))
    ref = weakref.ref(frame)
    del frame
    view = None  # noqa: F841 - drops the view's strong hold on its recent frames
    gc.collect()
    assert ref() is None
    with pytest.raises(RuntimeError, match="dropped"):
        _ = seen.points


def test_the_shared_table_is_bounded(folder, computed, monkeypatch):
    monkeypatch.setattr(ev_mod._SHARED, "size", 3)
    store = MemoryStore(folder)
    for i in range(N):
        frame_evidence(store[i])
    assert len(ev_mod._SHARED) == 3


def test_episodes_asking_at_once_compute_an_image_once(folder, monkeypatch):
    """Sixteen episodes starting together on one memory: each image's numbers are computed once."""
    import threading
    import time

    ms.PIXELS.clear()
    ev_mod._SHARED.clear()
    calls = []
    real = ev_mod._compute

    def slow(f):
        calls.append(f.frame_id)
        time.sleep(0.05)  # long enough for every thread to ask while it runs
        return real(f)

    monkeypatch.setattr(ev_mod, "_compute", slow)
    store = MemoryStore(folder)
    got: list = []
    start = threading.Barrier(8)

    def episode():
        view = MemoryView(store)
        start.wait()
        frame = preview(view[3])
        got.append((frame, frame_evidence(frame)))

    threads = [threading.Thread(target=episode) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert calls == [3] and len(got) == 8
    assert len({_numbers(e)[0].__repr__() for _, e in got}) == 1
    obj = next(iter(got[0][1].seen))
    assert all(np.array_equal(e.seen[obj].points, got[0][1].seen[obj].points) for _, e in got)
    ev_mod._SHARED.clear()


def test_the_shared_table_keeps_no_points(folder, computed):
    """Points read through one episode's frame go with that frame, not into the table."""
    store = MemoryStore(folder)
    for i in range(N):
        frame = store[i]
        for s in frame_evidence(frame).seen.values():
            assert s.points is not None
    for shared in ev_mod._SHARED.values():
        assert all(s.surface._pts is None for s in shared.seen.values())
