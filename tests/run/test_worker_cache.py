"""The per-process cache keeps room for the episodes a worker has in flight."""

from __future__ import annotations

from cgb.run.episode_runner import EpisodeRunner
from cgb.run.worker_cache import MAX_RENDERERS, WorkerCache


def test_room_grows_with_concurrency_and_never_shrinks():
    cache = WorkerCache(scenes=3, renderers=1)
    cache.fit(1)
    assert (cache.renderers.size, cache.scenes.size) == (1, 3)
    cache.fit(2)
    assert (cache.renderers.size, cache.scenes.size) == (2, 3)
    cache.fit(16)
    assert (cache.renderers.size, cache.scenes.size) == (MAX_RENDERERS, MAX_RENDERERS + 1)
    cache.fit(1)
    assert cache.renderers.size == MAX_RENDERERS


def test_episode_runner_fits_its_cache():
    cache = WorkerCache(renderers=1)
    EpisodeRunner(4, cache=cache)
    assert cache.renderers.size == min(4, MAX_RENDERERS)


def test_alternating_scenes_reuse_their_renderers():
    """Episodes of two scenes in turn build two renderers, not one per episode."""
    cache = WorkerCache(renderers=1)
    cache.fit(4)
    built = []

    def make(key):
        built.append(key)
        return object()

    for key in ["a", "b"] * 5:
        cache.renderers.get_or(key, lambda k=key: make(k))
    assert built == ["a", "b"]
