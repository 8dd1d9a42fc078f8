"""Views kept lazily: pixels in a bounded cache, drawn again (bit-identical) when they fell out."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cgb.env.environment import GroundingEnv
from cgb.env.truth import truth_of
from cgb.geometry import Intrinsics
from cgb.lazyframe import ByteLRU
from cgb.render import Renderer, lazy
from cgb.render.testing import box_room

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
