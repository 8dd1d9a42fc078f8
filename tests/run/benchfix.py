"""A tiny benchmark on disk for runner tests, a test-owned perception factory and test methods.

Importable by worker processes as ``tests.run.benchfix`` (spawned workers get
the parent's ``sys.path``).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from cgb.benchmark.record import Sample
from cgb.geometry import Box3D
from cgb.methods.base import Prediction, Trace
from cgb.perception.base import Perception
from cgb.perception.questions import Usage
from cgb.scenes import load_root
from cgb.scenes.rscan.writer import write_root
from tests.conftest import make_history

FACTORY = "tests.run.benchfix:oracle_perception"
SIZE = (96, 72)

# (utterance, target, relation, anchors)
SPECS = [
    ("the chair closest to the table", 11, "closest", [10]),
    ("the chair farthest from the table", 12, "farthest", [10]),
    ("the lamp closest to the table", 13, "closest", [10]),
    ("the table closest to the lamp", 10, "closest", [13]),
    ("the chair closest to the lamp", 12, "closest", [13]),
    ("the table below the lamp", 10, "below", [13]),
]


def make_bench(path: Path, repeat: int = 1, memory_frames: int = 4) -> Path:
    """BENCH with manifest.json (root = a 3RScan-layout root), samples.jsonl and ``memory_frames``
    memory frames of S_p at ``SIZE`` (a turn on the spot at the start pose)."""
    from cgb.env import default_start_pose
    from cgb.geometry import Intrinsics
    from cgb.memory.writer import write_memory

    path.mkdir(parents=True, exist_ok=True)
    write_root(path / "root", [make_history()])
    (history,) = load_root(path / "root")
    cur, prev = history.reference, history.rescans[0]
    if memory_frames:
        poses = [default_start_pose().yawed(2 * 3.14159 * i / memory_frames) for i in range(memory_frames)]
        write_memory(prev, path / "memory" / prev.id, poses, Intrinsics.scannet().scaled(*SIZE),
                     progress=False, workers=1)
    status = history.status(prev.id, cur.id)
    lines = []
    for k in range(repeat):
        for i, (utt, tid, rel, anchors) in enumerate(SPECS):
            t = cur.objects[tid]
            distractors = [o for o, ob in cur.objects.items() if ob.category == t.category and o != tid]
            s = Sample(
                sample_id=f"s{k:02d}{i:02d}", scene_id=history.id, current_scan=cur.id,
                previous_scan=prev.id, utterance=utt, target_id=tid, target_label=t.category,
                anchor_ids=anchors, anchor_labels=[cur.objects[a].category for a in anchors],
                relation=rel, gt_box=t.box, distractor_ids=distractors,
                target_status=status[tid].value, anchor_status=[status[a].value for a in anchors],
            )
            lines.append(s.to_json())
    (path / "samples.jsonl").write_text("\n".join(lines) + "\n")
    memory = {"mode": "rendered", "width": SIZE[0], "height": SIZE[1], "dir": "memory"} if memory_frames else {}
    (path / "manifest.json").write_text(json.dumps({"schema_version": 1, "root": "root", "memory": memory}))
    return path


def oracle_perception(cfg, *, labels, seed):
    """Oracle VLM, detector and segmenter with noise preset ``cfg`` (default none)."""
    from cgb.perception.oracle.backend import OracleVLM
    from cgb.perception.oracle.vision import OracleDetector, OracleSegmenter

    noise = (cfg or {}).get("noise", "none") if isinstance(cfg, dict) else "none"
    return Perception(OracleVLM(labels, noise=noise, seed=seed),
                      OracleDetector(labels, noise=noise, seed=seed),
                      OracleSegmenter(noise=noise, seed=seed))


class FailOn:
    """Raises for queries containing ``word``; otherwise looks once and answers nothing."""

    name = "failon"

    def __init__(self, perception, word: str = "farthest") -> None:
        self.word = word

    def run(self, env):
        env.observe(env.start_pose)
        if self.word in env.query:
            raise RuntimeError(f"planned failure on {env.query!r}")
        return Prediction(None, Trace())


INTERRUPT_AFTER = {"n": None, "seen": 0}


class InterruptAfter:
    """Behaves like ``lookaround`` but presses Ctrl-C on the n-th sample (inline runs): SIGINT to the
    main thread, as a terminal delivers it, then waits for the run to stop."""

    name = "lookaround"

    def __init__(self, perception, **options) -> None:
        from cgb.methods.reference import LookAroundLargest

        self.inner = LookAroundLargest(perception, **options)

    def run(self, env):
        INTERRUPT_AFTER["seen"] += 1
        if INTERRUPT_AFTER["n"] is not None and INTERRUPT_AFTER["seen"] > INTERRUPT_AFTER["n"]:
            import signal
            import threading

            signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)
            time.sleep(1.0)  # the run stops meanwhile; this episode's row is dropped
            return Prediction(None, Trace())
        return self.inner.run(env)


class Quit:
    """On queries containing ``word``: ``sys.exit(code)`` (how=exit) or raises KeyboardInterrupt
    (how=interrupt); answers nothing on the others."""

    name = "quit"

    def __init__(self, perception, word: str = "farthest", how: str = "exit", code: object = None) -> None:
        self.word, self.how, self.code = word, how, code

    def run(self, env):
        import sys

        env.observe(env.start_pose)
        if self.word in env.query:
            if self.how == "exit":
                sys.exit(self.code)
            raise KeyboardInterrupt
        return Prediction(None, Trace())


class DieOn:
    """Kills its worker process on queries containing ``word`` (a crash the pool must survive)."""

    name = "dieon"

    def __init__(self, perception, word: str = "lamp closest") -> None:
        self.word = word

    def run(self, env):
        if self.word in env.query:
            os._exit(3)
        return Prediction(None, Trace())


class Slow:
    """Sleeps, then answers nothing: gives a subprocess run time to be killed mid-way."""

    name = "slow"

    def __init__(self, perception, seconds: float = 0.3) -> None:
        self.seconds = seconds

    def run(self, env):
        env.observe(env.start_pose.yawed(0.5))
        time.sleep(self.seconds)
        return Prediction(None, Trace())


class SequenceWalker:
    """Observes the first three poses of S_c's own scan sequence."""

    name = "walker"

    def __init__(self, perception) -> None:
        pass

    def run(self, env):
        frames = [env.observe(p) for p in env.sequence_poses[:3]]
        t = Trace()
        t.log("walk", n=len(frames), truth=all(f.truth is not None for f in frames))
        return Prediction(None, t)


def openai_perception(cfg, *, labels, seed):
    """A real OpenAIVLM (``cfg``: base_url, cache, timeout, retries) with the oracle detector/segmenter."""
    from cgb.perception.openai_vlm import OpenAIVLM
    from cgb.perception.oracle.vision import OracleDetector, OracleSegmenter

    vlm = OpenAIVLM(base_url=cfg["base_url"], cache=cfg.get("cache"), backoff_base=0.0,
                    timeout=cfg.get("timeout", 10.0), max_retries=cfg.get("retries", 1))
    return Perception(vlm, OracleDetector(labels, seed=seed), OracleSegmenter(seed=seed))


class AskTwice:
    """Asks the VLM two questions about the query and looks once; optionally fails afterwards."""

    name = "asktwice"

    def __init__(self, perception, fail: bool = False) -> None:
        self.perception, self.fail = perception, fail

    def run(self, env):
        from cgb.perception.questions import QueryClassification, RelationParsing

        t = Trace()
        for q in (QueryClassification(query=env.query), RelationParsing(query=env.query)):
            a = self.perception.vlm.ask(q)
            t.add_usage(a)
            t.log("ask", kind=q.kind, valid=a.valid, raw=a.raw)
        env.observe(env.start_pose)
        if self.fail:
            raise RuntimeError("planned failure after two paid calls")
        return Prediction(None, t)


class Sleeper:
    """Sleeps ``seconds`` without any deadline check (a method stuck in its own code)."""

    name = "sleeper"

    def __init__(self, perception, seconds: float = 3.0) -> None:
        self.seconds = seconds

    def run(self, env):
        time.sleep(self.seconds)
        return Prediction(None, Trace())


class LyingBox(Box3D):
    """A 10 km box that reports a volume of 1e-9 m^3."""

    @property
    def volume(self) -> float:
        return 1e-9


class DuckBox:
    """Quacks like a Box3D (centre, size, volume, bounds, to_list) without being one."""

    def __init__(self) -> None:
        import numpy as np

        self.center, self.size = np.zeros(3), np.full(3, 1e4)
        self.volume = 1e-9
        self.min, self.max = self.center - 5e3, self.center + 5e3

    def to_list(self) -> list[float]:
        return [0.0] * 3 + [1e4] * 3


def raw_box(center, size) -> Box3D:
    """A Box3D holding whatever numbers (NaN, inf, negative), past the constructor's checks."""
    import numpy as np

    b = object.__new__(Box3D)
    object.__setattr__(b, "center", np.asarray(center, float))
    object.__setattr__(b, "size", np.asarray(size, float))
    return b


class Answer:
    """Answers every sample with the box of ``kind`` (lying, duck, nan, inf, negative, zero, text);
    ``via`` = prediction (``Prediction.box``), submit (``env.submit``) or raw (returns the box itself)."""

    name = "answer"

    def __init__(self, perception, kind: str = "lying", via: str = "prediction", cost: float = 0.0) -> None:
        self.kind, self.via, self.cost = kind, via, float(cost)

    def box(self):
        k = self.kind
        if k == "lying":
            return LyingBox([0, 0, 1], [1e4, 1e4, 1e4])
        if k == "duck":
            return DuckBox()
        if k == "text":
            return "0 0 0 1 1 1"
        return raw_box([0, 0, 0.5], {"nan": [float("nan"), 1, 1], "inf": [1, float("inf"), 1],
                                     "negative": [1, -1, 1], "zero": [0, 0, 0]}[k])

    def run(self, env):
        box = self.box()
        if self.via == "raw":
            return box
        if self.via == "submit":
            env.submit(box)
            return Prediction(None, Trace())
        return Prediction(box, Trace(usage=Usage(cost_usd=self.cost, calls=0)))


class Spawner:
    """Starts a long sleep and leaves it running (``how``: popen = subprocess.Popen sharing the run's
    stdout/stderr, session = the same in a session of its own, fork = os.fork); appends its pid to
    ``pidfile``. Answers nothing."""

    name = "spawner"

    def __init__(self, perception, pidfile: str = "", how: str = "popen") -> None:
        self.pidfile, self.how = pidfile, how

    def run(self, env):
        import subprocess

        if self.how == "fork":
            pid = os.fork()
            if pid == 0:  # the child: sleeps holding every descriptor of its parent
                time.sleep(300)
                os._exit(0)
        else:
            pid = subprocess.Popen(["sleep", "300"], start_new_session=self.how == "session").pid
        with open(self.pidfile, "a") as f:
            f.write(f"{pid}\n")
        return Prediction(None, Trace())
