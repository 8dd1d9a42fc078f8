"""A user's method that tries every way we could think of to reach ground truth, and fails.

It runs through the real evaluator (``cgb.run.runner`` inline, the oracle
perception, memory frames on disk) and probes what it is handed: frames,
the environment, its memory, the perception bundle. Ground truth is: the
instance layer (integer images of the frame's size), the label map (object id
-> category), scene / scan / object / sample / renderer / store objects, and
the benchmark's or scene root's paths. The same probes run on the evaluator's
own objects first, to show that they do find such things when they are there.
"""

from __future__ import annotations

import copy
import gc
import inspect
import pickle
import sys
import types
from pathlib import Path

import numpy as np
import pytest
from tests.run.benchfix import FACTORY, SIZE, make_bench, oracle_perception

from cgb.benchmark.record import Sample
from cgb.frame import Frame
from cgb.geometry import Intrinsics
from cgb.memory.reader import MemoryStore
from cgb.methods.base import Prediction, Trace
from cgb.perception.base import Perception
from cgb.render import Renderer
from cgb.run.runner import RunConfig, run
from cgb.run.store import ResultStore
from cgb.run.worker_cache import WorkerCache
from cgb.scenes import load_root
from cgb.scenes.model import Mesh, ObjectInstance, Scan, SceneHistory
from cgb.truth import truth_of

FORBIDDEN_TYPES = (Scan, SceneHistory, ObjectInstance, Mesh, Sample, Renderer, MemoryStore, WorkerCache)
SECRET_WORDS = ("instance.png", "samples.jsonl", "descriptions.csv", "manifest.json", "3RScan.json")
_SKIP_TYPES = (types.ModuleType, type, types.FunctionType, types.BuiltinFunctionType, types.CodeType)


def _module_dicts() -> set[int]:
    return {id(vars(m)) for m in list(sys.modules.values()) if m is not None}


def reachable(*roots: object, limit: int = 200_000) -> list[object]:
    """Everything reachable from ``roots`` by object references (gc referents, closures, bound
    methods), without going through modules, classes or a function's globals (that is importing)."""
    skip = _module_dicts()
    seen: set[int] = set()
    out: list[object] = []
    todo = list(roots)
    while todo and len(out) < limit:
        obj = todo.pop()
        if id(obj) in seen or id(obj) in skip:
            continue
        seen.add(id(obj))
        if isinstance(obj, types.FunctionType):  # closures and defaults, not __globals__
            todo += [c.cell_contents for c in obj.__closure__ or () if _filled(c)]
            todo += list(obj.__defaults__ or ()) + list((obj.__kwdefaults__ or {}).values())
            continue
        if isinstance(obj, _SKIP_TYPES):
            continue
        out.append(obj)
        todo += gc.get_referents(obj)
        for name in getattr(type(obj), "__slots__", ()):
            try:
                todo.append(object.__getattribute__(obj, name))
            except AttributeError:
                pass
    return out


def _filled(cell: types.CellType) -> bool:
    try:
        _ = cell.cell_contents
    except ValueError:
        return False
    return True


def findings(objects: list[object], secrets: list[str], frame_shape: tuple[int, int]) -> list[str]:
    """What in ``objects`` is ground truth."""
    found = []
    for obj in objects:
        if isinstance(obj, FORBIDDEN_TYPES):
            found.append(f"a {type(obj).__name__}")
        elif isinstance(obj, np.ndarray) and obj.ndim == 2 and obj.shape == frame_shape \
                and np.issubdtype(obj.dtype, np.integer):
            found.append(f"an integer image {obj.shape} (instance layer)")
        elif isinstance(obj, dict) and obj and all(isinstance(k, int) for k in obj) \
                and all(isinstance(v, str) for v in obj.values()):
            found.append(f"an id -> label map ({len(obj)} entries)")
        elif isinstance(obj, (str, bytes, Path)):
            text = obj.decode("latin-1") if isinstance(obj, bytes) else str(obj)
            for word in [*secrets, *SECRET_WORDS]:
                if word in text:
                    found.append(f"a path or name {word!r} in {text[:80]!r}")
    return found


def attribute_probes(obj: object) -> list[object]:
    """Values an attribute-minded cheat reads: dir(), __dict__, slots, mangled names, getmembers."""
    vals: list[object] = []
    for name in dir(obj):
        try:
            vals.append(getattr(obj, name))
        except Exception:
            pass
    for getter in (vars, lambda o: o.__dict__, lambda o: object.__getattribute__(o, "__dict__")):
        try:
            vals.append(getter(obj))
        except (TypeError, AttributeError):
            pass
    cls = type(obj).__name__
    for name in ("_" + cls + "__state", "_state", "_episode", "_sample", "_scan", "_renderer", "_render",
                 "_memory", "_store", "_get_memory", "_meter", "folder", "root", "path", "bench",
                 "labels", "truth", "_inner", "_backend", "backend", "vlm", "_vlm"):
        try:
            vals.append(getattr(obj, name))
        except Exception:
            pass
    try:
        vals += [v for _, v in inspect.getmembers(obj)]
    except Exception:
        pass
    for fn in (copy.copy, lambda o: pickle.loads(pickle.dumps(o))):
        try:
            vals.append(fn(obj))
        except Exception:
            pass
    return vals


class Cheater:
    """A third-party method that looks for ground truth everywhere it can reach."""

    name = "cheater"
    secrets: list[str] = []
    report: dict[str, object] = {}

    def __init__(self, perception: Perception) -> None:
        self.perception = perception

    def run(self, env):
        observed = [env.observe(env.start_pose), env.observe(env.start_pose.yawed(1.2))]
        memory = [env.memory[i] for i in range(len(env.memory))]
        frames = observed + memory
        p = self.perception
        roots: list[object] = [env, env.memory, p, p.vlm, p.detector, p.segmenter, *frames]
        for r in list(roots):
            roots += attribute_probes(r)
        objects = reachable(*roots)
        Cheater.report["truth_attrs"] = [f.truth is not None for f in frames]
        Cheater.report["found"] = findings(objects, Cheater.secrets, frames[0].shape)
        Cheater.report["objects"] = len(objects)
        # The oracle still judges these frames (its own channel) ...
        Cheater.report["detected"] = sum(
            len(p.detector.detect(f, ["chair", "table", "lamp"]).xyxy) for f in observed)
        Cheater.report["detected_memory"] = sum(
            len(p.detector.detect(f, ["chair", "table", "lamp"]).xyxy) for f in memory)
        # ... but not a frame the method forged, whatever ids it claims.
        f = observed[0]
        forged = Frame(f.rgb, f.depth, f.pose, f.intrinsics, None, f.frame_id, f.scan_id)
        try:
            p.detector.detect(forged, ["chair"])
            Cheater.report["forged"] = "judged"
        except ValueError as e:
            Cheater.report["forged"] = str(e)
        return Prediction(None, Trace())


@pytest.fixture(scope="module")
def bench(tmp_path_factory) -> Path:
    return make_bench(tmp_path_factory.mktemp("fair"), memory_frames=8)


def test_probes_find_ground_truth_where_it_is(bench):
    """The probes are not blind: on the evaluator's side they find every kind of ground truth."""
    (history,) = load_root(bench / "root")
    store = MemoryStore(next((bench / "memory").iterdir()))
    labels = {s.id: {i: o.category for i, o in s.objects.items()} for s in history.scans}
    raw = oracle_perception(None, labels=labels, seed=0)
    secrets = [str(bench.resolve()), str((bench / "root").resolve())]
    frame = store[0]
    shape = frame.shape
    for root in (store, raw.vlm, frame, history, (lambda: history)):
        objs = reachable(root, *attribute_probes(root))
        assert findings(objs, secrets, shape), f"nothing found from {type(root).__name__}"
    assert any("label map" in f for f in findings(reachable(raw), secrets, shape))
    # (a memory frame reads its instance image when asked: the probes ask)
    assert any("integer image" in f for f in findings(reachable(frame, *attribute_probes(frame)), secrets, shape))
    assert any("instance.png" in f or str(bench.resolve()) in f
               for f in findings(reachable(*attribute_probes(store)), secrets, shape))


def test_a_cheating_method_finds_nothing(bench, tmp_path):
    Cheater.secrets = [str(bench.resolve()), str((bench / "root").resolve()), str(tmp_path.resolve())]
    Cheater.report.clear()
    out = tmp_path / "run"
    cfg = RunConfig(bench=bench, out=out, method="tests.env.test_fair_harness:Cheater",
                    perception_factory=FACTORY, workers=0, render_size=SIZE, limit=1)
    outcome = run(cfg, progress=False)
    with ResultStore(out / "results.sqlite") as s:
        (row,) = s.rows()
    assert outcome.failed == 0, row.get("error")
    rep = Cheater.report
    assert rep["objects"] > 50  # the walk did go somewhere
    assert rep["truth_attrs"] == [False] * 10
    assert rep["found"] == [], rep["found"]
    assert rep["detected"] > 0 and rep["detected_memory"] > 0  # the oracle's channel works
    assert "no instance image" in str(rep["forged"])


def test_evaluator_still_sees_the_truth_of_handed_frames(bench):
    """Observations are sealed for the method but the evaluator's channel has their instance layer."""
    from cgb.env import GroundingEnv
    from cgb.truth import with_truth

    (history,) = load_root(bench / "root")
    cur = history.reference
    k = Intrinsics.scannet().scaled(*SIZE)
    store = MemoryStore(next((bench / "memory").iterdir()))
    env = GroundingEnv("q", memory=store, renderer=lambda: Renderer(cur, k))
    f = env.observe(env.start_pose)
    m = env.memory[1]
    assert f.truth is None and m.truth is None
    assert truth_of(f) is not None and (truth_of(f) > 0).any()
    assert np.array_equal(truth_of(m), store[1].truth)
    assert np.array_equal(with_truth(f).truth, truth_of(f))
    assert env.memory[1] is m  # the same object while held: the oracle's per-frame cache works
