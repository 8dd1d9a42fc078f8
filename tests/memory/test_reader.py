"""The lazy memory store: layers read on demand, thumbnails, a bounded cache, sealed frames stay lazy."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from cgb.env.memory_view import MemoryView
from cgb.env.preview import preview
from cgb.geometry import Intrinsics, pose_from_yaw_pitch
from cgb.memory import reader as ms
from cgb.memory.index import PREVIEW_STRIDE, THUMB_FILES, THUMB_INDEX, subsample
from cgb.memory.reader import MemoryStore
from cgb.memory.writer import write_memory
from cgb.perception.oracle.evidence import require_truth
from cgb.render.testing import box_room
from cgb.truth import truth_of

K = Intrinsics.scannet().scaled(96, 72)
N = 12


def _poses(n: int = N):
    return [pose_from_yaw_pitch((0.05 * i, -0.5, 1.4), math.radians(40 + 20 * i), -0.3) for i in range(n)]


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("mem")
    write_memory(box_room(), d, _poses(), K, progress=False)
    return d


@pytest.fixture(autouse=True)
def _cold_cache():
    ms.PIXELS.clear()
    yield
    ms.PIXELS.clear()


def test_nothing_is_read_until_looked_at(folder):
    store = MemoryStore(folder)
    frames = [store[i] for i in range(len(store))]  # a method holding every frame
    assert sum(store.reads.values()) == 0
    assert len(store.poses) == N and frames[3].pose.allclose(_poses()[3], atol=1e-6)
    _ = frames[2].rgb
    assert store.reads == {"rgb": 1}
    frames[2].depth, frames[2].depth, frames[5].depth
    assert store.reads == {"rgb": 1, "depth": 2}
    assert frames[5].truth is not None and store.reads["truth"] == 1


def test_a_method_touching_few_frames_reads_few(folder):
    """Through the environment's memory view, as a method sees it: sealed frames, decoded on use."""
    store = MemoryStore(folder)
    view = MemoryView(store)
    frames = [view[i] for i in range(len(view))]
    assert all(f.truth is None for f in frames)  # sealed
    assert sum(store.reads.values()) == 0
    for f in frames[:3]:
        f.rgb.mean()
    assert store.reads == {"rgb": 3}
    # The oracle reads the instance image through the evaluator's channel: one file, for that frame.
    assert require_truth(frames[1]).shape == K.shape
    assert store.reads == {"rgb": 3, "truth": 1}


def test_previews_of_every_frame_read_only_thumbnails(folder):
    store = MemoryStore(folder)
    view = MemoryView(store)
    small = [preview(view[i]) for i in range(len(view))]
    for p in small:
        p.depth.sum(), require_truth(p).sum()
    # Each thumbnail file opened once, each frame's thumbnail read once, no full frame decoded.
    assert store.reads == {"thumbs:depth": 1, "thumbs:truth": 1, "thumb:depth": N, "thumb:truth": N}
    assert small[0].shape == (K.height // PREVIEW_STRIDE, K.width // PREVIEW_STRIDE)
    assert preview(view[0]) is small[0]


def test_previews_are_exactly_subsampled_full_frames(folder, tmp_path):
    store = MemoryStore(folder)
    for i in (0, 7):
        f, p = store[i], store.preview(i)
        assert np.array_equal(p.rgb, subsample(f.rgb, PREVIEW_STRIDE))
        assert np.array_equal(p.depth, subsample(f.depth, PREVIEW_STRIDE))
        assert np.array_equal(p.truth, subsample(f.truth, PREVIEW_STRIDE))
        # Pixel u' of the preview is pixel 4 u' + 2 of the frame: the cameras agree.
        ray_full = f.intrinsics.pixel_rays()[2::4, 2::4][: p.shape[0], : p.shape[1]]
        assert np.allclose(p.intrinsics.pixel_rays(), ray_full, atol=1e-6)
    # A folder without thumbnails (an older build) gives the very same previews, from the full frames.
    import shutil

    old = tmp_path / "old"
    shutil.copytree(folder, old)
    for name in [*THUMB_FILES.values(), THUMB_INDEX]:
        (old / name).unlink()
    bare = MemoryStore(old)
    assert not bare.has_thumbnails()
    for i in (0, 7):
        a, b = bare.preview(i), store.preview(i)
        assert all(np.array_equal(getattr(a, k), getattr(b, k)) for k in ("rgb", "depth", "truth"))
    assert bare.reads["thumbs:depth"] == 0 and bare.reads["depth"] == 2
    # The next write_memory (a resumed build) adds them.
    write_memory(box_room(), old, _poses(), K, progress=False)
    assert MemoryStore(old).has_thumbnails()


def test_rewritten_frames_rewrite_the_thumbnails(tmp_path):
    scan = box_room()
    write_memory(scan, tmp_path, _poses(3), K, progress=False)
    moved = [p.translated_local((0, 0, -0.3)) for p in _poses(3)]
    write_memory(scan, tmp_path, moved, K, progress=False)
    store = MemoryStore(tmp_path)
    assert store.has_thumbnails()
    assert np.array_equal(store.preview(1).depth, subsample(store[1].depth, PREVIEW_STRIDE))


def test_sealed_observations_from_a_stored_sequence_stay_lazy(folder):
    from cgb.env.environment import GroundingEnv

    store = MemoryStore(folder)
    env = GroundingEnv("the chair", memory=store, renderer=lambda: pytest.fail("must not render"),
                       sequence=store, intrinsics=K)
    seen = [env.observe(p) for p in env.sequence_poses[:5]]
    assert [f.frame_id for f in seen] == [0, 1, 2, 3, 4] and all(f.truth is None for f in seen)
    assert sum(store.reads.values()) == 0
    assert truth_of(seen[4]).shape == K.shape and store.reads == {"truth": 1}


def test_cache_is_bounded_in_bytes(folder):
    frame_bytes = K.width * K.height * 4
    cache = ms.ByteLRU(3 * frame_bytes)
    store = MemoryStore(folder, cache=cache)
    for i in range(N):
        _ = store[i].depth
        assert cache.used <= 3 * frame_bytes
    assert store.reads["depth"] == N
    _ = store[N - 1].depth  # still cached
    assert store.reads["depth"] == N
    _ = store[0].depth  # evicted long ago: read again
    assert store.reads["depth"] == N + 1


def test_threads_reading_one_frame_decode_it_once(folder):
    store = MemoryStore(folder)
    out = []
    barrier = threading.Barrier(8)

    def read():
        barrier.wait()
        out.append(store[4].depth)

    threads = [threading.Thread(target=read) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert store.reads["depth"] == 1 and all(a is out[0] for a in out)
    with pytest.raises(ValueError):
        out[0][0, 0] = 1.0  # shared: read-only


def test_the_truth_channel_keeps_no_decoded_image(folder):
    """The evaluator's channel holds a loader for a memory frame, so the store's bounded cache decides."""
    from cgb import truth as channel

    store = MemoryStore(folder)
    f = MemoryView(store)[3]
    a, b = truth_of(f), truth_of(f)
    assert np.array_equal(a, b) and store.reads["truth"] == 1  # the second read is a cache hit
    assert callable(channel._TRUTH[f])


def test_rendered_observation_truth_is_kept_in_16_bits():
    from cgb import truth as channel
    from cgb.env.environment import GroundingEnv
    from cgb.render import Renderer

    class Eager:  # a renderer without render_lazy: its views are kept whole
        def __init__(self):
            self.inner = Renderer(box_room(), K)

        def render(self, pose):
            return self.inner.render(pose)

    env = GroundingEnv("the chair", memory=lambda: None, renderer=Eager(), intrinsics=K)
    f = env.observe(env.start_pose)
    source = channel._TRUTH[f]
    assert callable(source) and truth_of(f).dtype == np.int32 and (truth_of(f) > 0).any()


def test_a_preview_reads_its_own_thumbnail_not_the_stack(folder):
    """Two memories read in turn under a small cache: frames, not whole stacks, come and go."""
    store = MemoryStore(folder)
    frame = store.preview(5)
    before = ms.PIXELS.used
    truth = frame.truth
    k = store.intrinsics
    one = (k.height // PREVIEW_STRIDE) * (k.width // PREVIEW_STRIDE) * 2  # uint16 ids
    assert ms.PIXELS.used - before == one
    whole = np.load(folder / THUMB_FILES["truth"])
    assert np.array_equal(truth, whole[5].astype(np.int32))


@pytest.mark.parametrize("damage", ["truncate", "garbage", "shape"])
def test_damaged_thumbnails_name_the_file(folder, tmp_path, damage):
    import shutil

    d = tmp_path / "mem"
    shutil.copytree(folder, d)
    p = d / THUMB_FILES["depth"]
    if damage == "truncate":
        p.write_bytes(p.read_bytes()[:-100])
    elif damage == "garbage":
        p.write_bytes(b"not a numpy file at all")
    else:
        np.save(p, np.zeros((N, 3, 3), np.uint16))
    with pytest.raises(ms.MemoryStoreError, match=str(p.name)):
        _ = MemoryStore(d).preview(N - 1).depth
