"""Time dynamic stitching: 48 ScanNet-size frames (1296x968) -> 6 images of 2x4 tiles, 2048 px.

Run: .venv/bin/python benchmarks/stitching.py [n_frames] [repeats]
Prints the median and best wall time in ms (goal: <= 200 ms for 48 frames) and the CPU
time summed over threads (stable when other processes load the machine).
"""

from __future__ import annotations

import statistics
import sys
import time

import numpy as np

from cgb.perception.stitching import stitch


def main(n: int = 48, repeats: int = 9) -> None:
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 256, (968, 1296, 3), dtype=np.uint8) for _ in range(n)]
    stitch(frames, list(range(n)))  # warm up (fonts, thread pool)
    times, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = stitch(frames, list(range(n)))
        times.append((time.perf_counter() - t0) * 1000)
        cpu.append((time.process_time() - c0) * 1000)
    sizes = sorted({im.size for im in out})
    print(f"{n} frames -> {len(out)} images {sizes}: median {statistics.median(times):.0f} ms, "
          f"best {min(times):.0f} ms over {repeats} runs (CPU {statistics.median(cpu):.0f} ms, all threads)")


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:3]))
