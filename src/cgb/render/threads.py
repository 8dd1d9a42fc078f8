"""Threads of the software rasteriser (Mesa llvmpipe) per process, when several processes render.

llvmpipe starts one raster thread per core in every process that makes a GL
context; N rendering processes on C cores would run N x C of them. The
benchmark build's scan pool and the runner's worker pool both give each
process its share before its first GL context.
"""

from __future__ import annotations

import os


def limit_render_threads(render_threads: int) -> None:
    """Pool initializer: cap Mesa llvmpipe's raster threads in this process (before its GL context).

    With N workers on C cores each gets C // N (``render_threads_per_worker``). A user's value wins.
    """
    if render_threads > 0:
        os.environ.setdefault("LP_NUM_THREADS", str(render_threads))


def render_threads_per_worker(workers: int) -> int:
    """Cores per worker for the software rasteriser (at least 1)."""
    return max(1, (os.cpu_count() or 1) // max(1, workers))
