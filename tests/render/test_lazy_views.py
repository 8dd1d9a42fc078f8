"""Views kept lazily: pixels in a bounded cache, drawn again (bit-identical) when they fell out."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cgb.env.environment import GroundingEnv
from cgb.geometry import Intrinsics
from cgb.lazyframe import ByteLRU
from cgb.render import Renderer, lazy
from cgb.render.testing import box_room
from cgb.truth import truth_of

K = Intrinsics.scannet().scaled(96, 72)


@pytest.fixture
def small_cache(monkeypatch):
    view_bytes = K.width * K.height * (3 + 4 + 2)
    cache = ByteLRU(2 * view_bytes)  # room for two views
    monkeypatch.setattr(lazy, "DRAWN", cache)
    return cache


def test_dropped_views_are_drawn_again_identically(small_cache, monkeypatch):
    r = Renderer(box_room(), K)
    env = GroundingEnv("the box", memory=lambda: None, renderer=r, intrinsics=K)
    poses = [env.start_pose.yawed(math.radians(40 * i)) for i in range(6)]
    views = [env.observe(p) for p in poses]
    assert small_cache.used <= small_cache.budget
    renders = []
    real = r.render
    monkeypatch.setattr(r, "render", lambda pose, frame_id=-1: renders.append(1) or real(pose, frame_id))
    for v, p in zip(views, poses, strict=True):
        want = real(p)
        assert np.array_equal(v.rgb, want.rgb) and np.array_equal(v.depth, want.depth)
        assert np.array_equal(truth_of(v), want.truth) and truth_of(v).dtype == np.int32
        assert v.truth is None  # sealed, as before
    assert 1 <= len(renders) <= 6  # the first views were dropped and drawn again
    r.release()
    gone = views[0]
    small_cache.clear()
    with pytest.raises(RuntimeError, match="renderer is released"):
        _ = gone.depth


def test_a_view_looked_at_while_cached_is_not_drawn_again(small_cache, monkeypatch):
    r = Renderer(box_room(), K)
    env = GroundingEnv("the box", memory=lambda: None, renderer=r, intrinsics=K)
    v = env.observe(env.start_pose)
    monkeypatch.setattr(r, "render", lambda *a, **k: pytest.fail("redrawn"))
    for _ in range(3):
        assert v.rgb.shape == (72, 96, 3) and v.depth.shape == (72, 96)


RNG = np.random.default_rng(0)


@pytest.mark.parametrize("image", [
    np.zeros((72, 96), np.int32),
    np.full((1, 1), 7, np.int32),
    np.zeros((0, 5), np.int32),
    np.arange(12, dtype=np.int32).reshape(3, 4),  # every pixel its own run
    RNG.integers(0, 3, (40, 50)).astype(np.int32),
    np.repeat(np.array([[0, 70000, 3]], np.int32), 20, axis=0),  # ids past 16 bits
    np.array([[-1, -1, 4], [4, 4, 0]], np.int32),  # negative ids
    np.kron(RNG.integers(0, 50, (6, 8)), np.ones((12, 12), np.int64)),  # blocks, another dtype
], ids=["zeros", "one-pixel", "empty", "all-distinct", "noise", "wide-ids", "negative", "blocks-int64"])
def test_runs_give_the_image_back_exactly(image):
    runs = lazy.Runs(image)
    back = runs.decode()
    assert back.dtype == image.dtype and back.shape == image.shape
    assert np.array_equal(back, image)


def test_runs_of_flat_regions_are_small():
    image = np.kron(RNG.integers(0, 30, (4, 6)), np.ones((242, 216), np.int32)).astype(np.int32)
    assert image.shape == (968, 1296)
    assert lazy.Runs(image).nbytes < image.size * 2 / 50


def test_instance_images_are_read_without_drawing_again(small_cache, monkeypatch):
    r = Renderer(box_room(), K)
    env = GroundingEnv("the box", memory=lambda: None, renderer=r, intrinsics=K)
    poses = [env.start_pose.yawed(math.radians(40 * i)) for i in range(6)]
    want = [r.render(p).truth for p in poses]
    views = [env.observe(p) for p in poses]  # the first views' pixels are dropped by now
    monkeypatch.setattr(r, "render", lambda *a, **k: pytest.fail("drawn again for its instance image"))
    for v, t in zip(views, want, strict=True):
        got = truth_of(v)
        assert got.dtype == np.int32 and np.array_equal(got, t)
    assert not any(k[1] == "truth" for k in small_cache._items)  # the cache holds pixels only


def test_an_instance_image_that_does_not_code_small_is_cached_with_the_pixels(small_cache, monkeypatch):
    r = Renderer(box_room(), K)
    real = r.render

    def noisy(pose, frame_id=-1):  # every pixel its own run: coding would cost more than 16 bits
        f = real(pose, frame_id)
        f.truth = np.arange(f.truth.size, dtype=np.int32).reshape(f.truth.shape) % 60000
        return f

    monkeypatch.setattr(r, "render", noisy)
    env = GroundingEnv("the box", memory=lambda: None, renderer=r, intrinsics=K)
    v = env.observe(env.start_pose)
    assert np.array_equal(truth_of(v), noisy(env.start_pose).truth)
    assert any(k[1] == "truth" for k in small_cache._items)


def test_the_evaluators_copy_with_truth_does_not_read_colour_or_depth(small_cache, monkeypatch):
    from cgb.truth import with_truth

    r = Renderer(box_room(), K)
    env = GroundingEnv("the box", memory=lambda: None, renderer=r, intrinsics=K)
    poses = [env.start_pose.yawed(math.radians(40 * i)) for i in range(6)]
    views = [env.observe(p) for p in poses]
    real = r.render
    monkeypatch.setattr(r, "render", lambda *a, **k: pytest.fail("drawn again"))
    copies = [with_truth(v) for v in views]  # what the diagnostics score
    for c, p in zip(copies, poses, strict=True):
        assert c.pose == p and np.array_equal(c.truth, real(p).truth)
    monkeypatch.setattr(r, "render", real)
    assert np.array_equal(copies[0].depth, real(poses[0]).depth)  # colour and depth when asked for


def test_an_image_that_does_not_code_small_is_not_coded_again_on_each_redraw(small_cache, monkeypatch):
    r = Renderer(box_room(), K)
    real = r.render

    def noisy(pose, frame_id=-1):
        f = real(pose, frame_id)
        f.truth = np.arange(f.truth.size, dtype=np.int32).reshape(f.truth.shape) % 60000
        return f

    monkeypatch.setattr(r, "render", noisy)
    env = GroundingEnv("the box", memory=lambda: None, renderer=r, intrinsics=K)
    views = [env.observe(env.start_pose.yawed(math.radians(40 * i))) for i in range(4)]
    coded = []
    real_runs = lazy.Runs
    monkeypatch.setattr(lazy, "Runs", lambda image: coded.append(1) or real_runs(image))
    small_cache.clear()
    for v in views:
        _ = v.depth  # drawn again
    assert coded == []
