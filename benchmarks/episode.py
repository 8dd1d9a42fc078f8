"""Episodes at the paper's resolution: non-VLM seconds per sample, worker memory, VLM concurrency.

Run: PYTHONPATH=src .venv/bin/python benchmarks/episode.py [--bench DIR] [--samples 40]
     [--methods mcg,wg] [--frames 300] [--latency 2.0] [--rate-samples 250] [--keep DIR]

Without ``--bench`` a synthetic benchmark is made (``cgb synth`` rooms, ``cgb build``
at 1296x968); ``--frames N`` then re-renders every previous scan's memory along a denser
scanning path, so that memories hold about N frames (a real 3RScan sequence is long).

1. Per method, the first ``--samples`` samples of a run (tasks come grouped by scene) run
   one after another in a fresh worker process
   (oracle perception, one episode at a time): the median and p90 of the seconds each
   sample spends outside VLM calls (wall and CPU), and the process's peak RSS.
2. Against a local chat-completions server answering after ``--latency`` seconds, MCG with
   ``--workers 2`` and ``--concurrency`` 1, 4 and 16: samples per minute. Each VLM call
   is a real request through the ``openai`` client to that server; its answer is the one
   the oracle gave to the same call of the same sample in a recording pass run first (a
   real VLM computes nothing on this machine, the oracle does: replaying keeps its CPU out
   of the comparison), so the episodes' own work, rendering and the runner are all real.
   Ratios are printed side by side, with the CPU seconds per sample the workers spent and
   how the rows came in: the first after some seconds, then at a steady rate while the
   episodes in flight keep the cores busy (the rate between the 10% and the 90% row), then
   a drain once the last sample has started. 250 samples (the paper's test set) by default.
   With ``--keep DIR`` the recorded answers are kept and a later run on the same benchmark
   and samples replays them without recording again.

The machine's load (``os.getloadavg``) is printed with every figure: on a shared machine
compare ratios, not absolute seconds.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
SIZE = (1296, 968)


def load() -> str:
    a, b, c = os.getloadavg()
    return f"load {a:.1f} {b:.1f} {c:.1f} on {os.cpu_count() or 1} cores"


# -- the benchmark -----------------------------------------------------------------------------


def make_bench(tmp: Path, scenes: int, samples: int, frames: int | None) -> Path:
    from cgb.benchmark.build import build_benchmark
    from cgb.scenes.synthetic.generator import generate_root

    root, bench = tmp / "root", tmp / "bench"
    generate_root(root, scenes, 0)
    build_benchmark(root, bench, n_samples=samples, workers=2, progress=False)
    if frames:
        densify(bench, frames)
    return bench


def densify(bench: Path, frames: int) -> None:
    """Re-render each previous scan's memory along a denser path of about ``frames`` poses."""
    from cgb.benchmark.scene_loading import full_scan
    from cgb.benchmark.trajectory import scan_trajectory
    from cgb.memory.index import read_index
    from cgb.memory.writer import write_memory
    from cgb.run.runner import read_samples
    from cgb.run.worker_cache import WorkerCache

    cache = WorkerCache()
    root = cache.scene_root(str(bench))
    prev = sorted({(s.scene_id, s.previous_scan) for s in read_samples(bench)})
    for scene_id, scan_id in prev:
        folder = bench / "memory" / scan_id
        index = read_index(folder)
        scan = full_scan(root, cache.scene(root, scene_id).scan(scan_id))
        f, poses = 1.0, []
        for _ in range(6):  # denser spacing and turns until the path has enough frames
            poses = scan_trajectory(scan, spacing=0.25 * f, turn_deg=15.0 * f)
            if len(poses) >= frames:
                break
            f *= max(0.3, len(poses) / frames)
        t0 = time.perf_counter()
        write_memory(scan, folder, poses[:max(frames, 1)], index.intrinsics, progress=False)
        print(f"  memory {scan_id}: {index.count} -> {min(len(poses), frames)} frames "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)


# -- 1. non-VLM time and memory, in a child process ----------------------------------------------


class _TimedVLM:
    """The oracle VLM, timing its calls (wall and this process's CPU)."""

    wall = 0.0
    cpu = 0.0

    def __init__(self, inner: Any) -> None:
        self.inner, self.name = inner, inner.name

    def ask(self, question: Any) -> Any:
        w, c = time.perf_counter(), time.process_time()
        try:
            return self.inner.ask(question)
        finally:
            _TimedVLM.wall += time.perf_counter() - w
            _TimedVLM.cpu += time.process_time() - c


def timed_oracle(cfg: Any, *, labels: Any, seed: int) -> Any:
    """Perception factory: the default oracle bundle with a timed VLM."""
    from cgb.perception.factory import build_perception

    p = build_perception(cfg, labels=labels, seed=seed)
    p.vlm = _TimedVLM(p.vlm)
    return p


def child(bench: Path, method: str, n: int) -> None:
    """Run ``n`` samples inline; print one JSON line per sample and the peak RSS."""
    # The factory runs in the copy of this module imported as benchmarks.episode, not in __main__.
    from benchmarks.episode import _TimedVLM as timed

    from cgb.run.runner import RunConfig, make_tasks, read_samples
    from cgb.run.tasks import run_one

    cfg = RunConfig(bench=bench, out=bench / "unused", method=method,
                    perception_factory="benchmarks.episode:timed_oracle")

    # The first n samples in the order a run takes them (by scene): each scene's loading is
    # shared by its samples as in a run; the file's first n can be one relation over every scene.
    for task in make_tasks(cfg, read_samples(bench))[:n]:
        timed.wall = timed.cpu = 0.0
        w, c = time.perf_counter(), time.process_time()
        row = run_one(task)
        wall, cpu = time.perf_counter() - w, time.process_time() - c
        print(json.dumps({"sample": row["sample_id"], "status": row["status"], "error": row.get("error"),
                          "wall": wall, "cpu": cpu, "vlm_wall": timed.wall, "vlm_cpu": timed.cpu,
                          "actions": row.get("actions")}), flush=True)
    print(json.dumps({"peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}), flush=True)


def non_vlm(bench: Path, method: str, n: int) -> dict[str, Any]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), str(ROOT), os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, __file__, "--child", method, "--bench", str(bench), "--samples", str(n)],
                         capture_output=True, text=True, env=env, cwd=ROOT)
    if out.returncode != 0:
        raise RuntimeError(f"{method}: child failed\n{out.stderr[-3000:]}")
    rows = [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]
    rss = rows.pop()["peak_rss_mb"]
    wall = sorted(r["wall"] - r["vlm_wall"] for r in rows)
    cpu = sorted(r["cpu"] - r["vlm_cpu"] for r in rows)
    p90 = max(0, int(round(0.9 * len(wall))) - 1)
    return {"n": len(rows), "failed": sum(r["status"] != "ok" for r in rows), "median_wall": statistics.median(wall),
            "p90_wall": wall[p90], "median_cpu": statistics.median(cpu), "p90_cpu": cpu[p90],
            "actions": statistics.mean(r["actions"] or 0 for r in rows), "rss_mb": rss}


# -- 2. samples per minute against a slow server -------------------------------------------------


class _Server:
    """A chat-completions endpoint on 127.0.0.1 that answers ``{"verifiable": false}`` after ``latency`` s."""

    def __init__(self, latency: float) -> None:
        self.latency = latency
        self.requests = 0
        self.inflight = self.peak = 0
        self._lock = threading.Lock()

    def __enter__(self) -> _Server:
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *a: Any) -> None:
                pass

            def do_POST(self) -> None:  # noqa: N802 - http.server's name
                self.rfile.read(int(self.headers.get("Content-Length") or 0))
                with server._lock:
                    server.requests += 1
                    server.inflight += 1
                    server.peak = max(server.peak, server.inflight)
                time.sleep(server.latency)
                body = json.dumps({"id": "x", "object": "chat.completion", "created": 0, "model": "latency",
                                   "choices": [{"index": 0, "finish_reason": "stop", "message": {
                                       "role": "assistant", "content": '{"verifiable": false}'}}],
                                   "usage": {"prompt_tokens": 10, "completion_tokens": 5, "total_tokens": 15}})
                with server._lock:
                    server.inflight -= 1
                data = body.encode()
                self.send_response(200)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

        class Server(ThreadingHTTPServer):
            request_queue_size = 256  # many workers connecting at once: no refused connections

        self._httpd = Server(("127.0.0.1", 0), Handler)
        self._httpd.daemon_threads = True
        threading.Thread(target=self._httpd.serve_forever, daemon=True).start()
        self.url = f"http://127.0.0.1:{self._httpd.server_address[1]}/v1"
        return self

    def __exit__(self, *exc: Any) -> None:
        self._httpd.shutdown()
        self._httpd.server_close()


class _Recording:
    """The oracle's answers to one sample's calls, in order, saved to ``DIR/<seed>.pkl``."""

    def __init__(self, oracle: Any, path: Path) -> None:
        self.oracle, self.name, self.path, self.answers = oracle, oracle.name, path, []

    def ask(self, question: Any) -> Any:
        import pickle

        answer = self.oracle.ask(question)
        self.answers.append(answer)
        tmp = self.path.with_suffix(".tmp")
        tmp.write_bytes(pickle.dumps(self.answers))
        os.replace(tmp, self.path)
        return answer


class _Replay:
    """Each ask is one real request to the slow server (its latency), answered with the recording."""

    def __init__(self, path: Path, url: str) -> None:
        import pickle

        from cgb.perception.openai_vlm import OpenAIVLM

        self.answers, self.name = pickle.loads(path.read_bytes()), "oracle/none+latency"
        self.remote = OpenAIVLM("latency", base_url=url, cache=None, backoff_base=0.1, timeout=120)

    def ask(self, question: Any) -> Any:
        from cgb.perception.questions import QueryClassification

        self.remote.ask(QueryClassification(query="latency"))
        return self.answers.pop(0)


def latency_oracle(cfg: Any, *, labels: Any, seed: int) -> Any:
    """Perception factory: oracle perception whose VLM records its answers (``cfg['url']`` None)
    or replays them, each after a call to the server at ``cfg['url']``."""
    import logging

    from cgb.perception.factory import build_perception

    logging.getLogger("cgb.perception.openai_vlm").setLevel(logging.ERROR)  # "no price for 'latency'"
    p = build_perception(None, labels=labels, seed=seed)
    path = Path(cfg["answers"]) / f"{seed}.pkl"
    p.vlm = _Recording(p.vlm, path) if cfg["url"] is None else _Replay(path, cfg["url"])
    return p


def _cpu(who: int) -> float:
    r = resource.getrusage(who)
    return r.ru_utime + r.ru_stime


def rate(bench: Path, out: Path, url: str | None, answers: Path, n: int, concurrency: int,
         workers: int) -> dict[str, Any]:
    """One run of ``n`` samples: its rate, counts, CPU per sample, and how the rows came in over time."""
    import shutil

    from cgb.run.runner import RunConfig, read_samples, run
    from cgb.run.store import ResultStore

    shutil.rmtree(out, ignore_errors=True)
    ids = [s.sample_id for s in read_samples(bench)[:n]]
    cfg = RunConfig(bench=bench, out=out, method="mcg", perception={"url": url, "answers": str(answers)},
                    workers=workers, perception_factory="benchmarks.episode:latency_oracle", samples=ids,
                    concurrency=concurrency)
    t0, w0 = time.perf_counter(), time.time()
    kids, me = _cpu(resource.RUSAGE_CHILDREN), _cpu(resource.RUSAGE_SELF)
    o = run(cfg, progress=False)  # its workers have exited (and been waited for) when it returns
    wall = time.perf_counter() - t0
    per = 1.0 / max(o.done, 1)
    with ResultStore(out / "results.sqlite", readonly=True) as store:
        times = [(r["started"], r["finished"]) for r in store if r["status"] == "ok"]
    return {"spm": 60.0 * o.done / wall, "done": o.done, "failed": o.failed,
            "cpu": (_cpu(resource.RUSAGE_CHILDREN) - kids) * per, "parent": (_cpu(resource.RUSAGE_SELF) - me) * per,
            **phases(times, w0, wall)}


def phases(times: list[tuple[float, float]], t0: float, wall: float) -> dict[str, float]:
    """How a run's rows came in: seconds to the first, samples/min between the 10% and the
    90% of them (the pipeline full), and the seconds after the last sample started."""
    ends = sorted(f - t0 for _, f in times)
    if len(ends) < 10:
        return {"first_s": ends[0] if ends else wall, "steady": float("nan"), "drain_s": float("nan")}
    a, b = len(ends) // 10, (9 * len(ends)) // 10
    steady = 60.0 * (b - a) / max(ends[b] - ends[a], 1e-9)
    return {"first_s": ends[0], "steady": steady, "drain_s": wall - (max(s for s, _ in times) - t0)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bench", type=Path, help="An existing benchmark at 1296x968 (default: make one).")
    ap.add_argument("--scenes", type=int, default=12, help="Synthetic scenes (about 21 samples each).")
    ap.add_argument("--samples", type=int, default=40, help="Samples per method for the non-VLM figures.")
    ap.add_argument("--methods", default="mcg,wg")
    ap.add_argument("--frames", type=int, default=300, help="Frames per memory (0: as built).")
    ap.add_argument("--latency", type=float, default=2.0, help="Seconds the test server takes per call.")
    ap.add_argument("--rate-samples", type=int, default=250,
                    help="Samples per concurrency level; 250 is the paper's test set. Every run spends its "
                         "first and last ~20 s filling and draining the episodes in flight, so fewer "
                         "samples measure that more than the rate.")
    ap.add_argument("--concurrency", default="1,4,16")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--keep", type=Path, help="Make the benchmark here and keep it.")
    ap.add_argument("--parts", default="1,2", help="Which figures: 1 (non-VLM time, memory), 2 (concurrency).")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    a = ap.parse_args()
    sys.path.insert(0, str(ROOT))  # the perception factories below are imported as benchmarks.episode
    if a.child:
        child(a.bench, a.child, a.samples)
        return
    with tempfile.TemporaryDirectory() as td:
        tmp = a.keep or Path(td)
        bench = a.bench
        if bench is None:
            t0 = time.perf_counter()
            size = max(a.samples, a.rate_samples)  # enough for both parts
            print(f"making a benchmark: {a.scenes} scenes, {size} samples, {SIZE[0]}x{SIZE[1]} ({load()})")
            bench = make_bench(tmp, a.scenes, size, a.frames or None)
            print(f"  done in {time.perf_counter() - t0:.0f} s")
        from cgb.memory.index import read_index

        counts = [read_index(d).count for d in sorted((bench / "memory").iterdir())]
        print(f"benchmark {bench}: memories of {min(counts)}-{max(counts)} frames")
        parts = {p.strip() for p in a.parts.split(",")}
        if "1" in parts:
            non_vlm_table(bench, a.methods.split(","), a.samples)
        if "2" in parts:
            rates(bench, tmp, a)


def non_vlm_table(bench: Path, methods: list[str], n: int) -> None:
    print(f"\n1. one worker, one episode at a time, oracle perception, {SIZE[0]}x{SIZE[1]}")
    print(f"{'method':<8} {'n':>3} {'non-VLM s median':>17} {'p90':>6} {'CPU s median':>13} {'p90':>6} "
          f"{'C_a':>5} {'peak RSS MB':>12}   load")
    for m in methods:
        r = non_vlm(bench, m, n)
        print(f"{m:<8} {r['n']:>3} {r['median_wall']:>17.2f} {r['p90_wall']:>6.2f} {r['median_cpu']:>13.2f} "
              f"{r['p90_cpu']:>6.2f} {r['actions']:>5.1f} {r['rss_mb']:>12.0f}   {load()}"
              + (f"  ({r['failed']} failed)" if r["failed"] else ""), flush=True)


def rates(bench: Path, tmp: Path, a: argparse.Namespace) -> None:
    from cgb.run.runner import read_samples

    levels = [int(c) for c in a.concurrency.split(",")]
    n = min(a.rate_samples, len(read_samples(bench)))  # the benchmark may hold fewer
    print(f"\n2. mcg, --workers {a.workers}, a VLM of {a.latency:g} s latency (local server), {n} samples")
    answers = tmp / "answers"
    answers.mkdir(parents=True, exist_ok=True)
    # With --keep, a later run on the same benchmark replays the answers recorded before.
    mark = answers / "recorded.json"
    ids = [s.sample_id for s in read_samples(bench)[:n]]
    if mark.is_file() and json.loads(mark.read_text()) == {"bench": str(bench), "samples": ids}:
        print(f"recording pass: reusing the answers in {answers}")
    else:
        r = rate(bench, tmp / "record", None, answers, n, 1, a.workers)
        print(f"recording pass (oracle, no latency): {r['spm']:6.2f} samples/min, {r['done']} done, "
              f"{r['failed']} failed")
        if not r["failed"]:
            mark.write_text(json.dumps({"bench": str(bench), "samples": ids}))
    base = None
    with _Server(a.latency) as server:
        for c in levels:
            r0 = server.requests
            r = rate(bench, tmp / f"rate-c{c}", server.url, answers, n, c, a.workers)
            base = base or r
            print(f"--concurrency {c:>2}: {r['spm']:6.2f} samples/min ({r['spm'] / base['spm']:5.2f}x)  "
                  f"{r['done']} done, {r['failed']} failed, {server.requests - r0} calls, peak {server.peak} "
                  f"in flight   {load()}", flush=True)
            print(f"    CPU s/sample: workers {r['cpu']:.2f}, runner and server {r['parent']:.2f}; first row "
                  f"after {r['first_s']:.0f} s, {r['steady']:.2f} samples/min from the 10% to the 90% row "
                  f"({r['steady'] / base['steady']:.2f}x), {r['drain_s']:.0f} s after the last start", flush=True)
            server.peak = 0


if __name__ == "__main__":
    main()
