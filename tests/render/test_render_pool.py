"""The renderer in process pools: each worker makes its own GL context."""

from __future__ import annotations

import math
import multiprocessing as mp
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from cgb.geometry import Intrinsics, pose_from_yaw_pitch
from cgb.render import Renderer
from cgb.render.context import RenderContextError
from cgb.render.testing import box_room

K = Intrinsics.scannet().scaled(96, 72)
YAWS = [0.0, 90.0, 180.0, 270.0]


def _render(yaw_deg: float) -> tuple[float, int]:
    f = Renderer(box_room(), K).render(pose_from_yaw_pitch((0, 0, 1.4), math.radians(yaw_deg), -0.3))
    return float(f.depth.sum()), int(f.truth.sum())


def _check(got, expected) -> None:
    assert [g[1] for g in got] == [e[1] for e in expected]  # ids exact
    assert np.allclose([g[0] for g in got], [e[0] for e in expected], rtol=1e-5)
    assert all(g[1] > 0 for g in got)


@pytest.mark.parametrize("method", ["spawn", "forkserver"])
def test_two_workers_render_like_the_parent(method):
    expected = [_render(y) for y in YAWS]
    with mp.get_context(method).Pool(2) as pool:
        got = pool.map(_render, YAWS, chunksize=1)
    _check(got, expected)


def test_fork_after_parent_context_is_a_clear_error_not_a_hang():
    _render(0.0)  # the parent now has a context
    with mp.get_context("fork").Pool(1) as pool:
        res = pool.apply_async(_render, (0.0,))
        with pytest.raises(RenderContextError, match="spawn"):
            res.get(timeout=60)


def test_fork_pool_works_when_the_parent_has_not_rendered():
    script = textwrap.dedent(
        """
        import multiprocessing as mp, sys
        sys.path.insert(0, %r)
        from test_render_pool import YAWS, _render
        with mp.get_context("fork").Pool(2) as pool:
            got = pool.map(_render, YAWS, chunksize=1)
        print(repr(got))
        """
    ) % (str(__import__("pathlib").Path(__file__).parent),)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    got = eval(out.stdout.strip())
    _check(got, [_render(y) for y in YAWS])


def test_threads_share_the_context_safely():
    from concurrent.futures import ThreadPoolExecutor

    expected = [_render(y) for y in YAWS]
    with ThreadPoolExecutor(4) as pool:
        got = list(pool.map(_render, YAWS * 3))
    _check(got, expected * 3)
