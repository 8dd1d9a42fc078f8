from __future__ import annotations

import pytest

from cgb.run.runner import RunConfig, run
from cgb.run.store import ResultStore
from tests.run.benchfix import FACTORY, SIZE, make_bench


@pytest.mark.slow
def test_ray_executor_runs_the_same_task_function(tmp_path):
    ray = pytest.importorskip("ray")
    from cgb.run.executors import InlineExecutor, RayExecutor

    bench = make_bench(tmp_path / "bench")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             runtime_env={"env_vars": {"PYTHONPATH": ":".join(__import__("sys").path)}})
    try:
        cfg = RunConfig(bench=bench, out=tmp_path / "ray", method="lookaround", executor="ray",
                        perception_factory=FACTORY, workers=2, render_size=SIZE)
        o = run(cfg, executor=RayExecutor(2, concurrency=2), progress=False)
        assert (o.done, o.failed) == (6, 0)
    finally:
        ray.shutdown()
    ref = RunConfig(bench=bench, out=tmp_path / "inline", method="lookaround",
                    perception_factory=FACTORY, workers=0, render_size=SIZE)
    run(ref, executor=InlineExecutor(), progress=False)

    def table(p):
        return {r["sample_id"]: (r["status"], round(r["iou"], 9), r["actions"])
                for r in ResultStore(p / "results.sqlite").rows()}

    assert table(tmp_path / "ray") == table(tmp_path / "inline")
    assert all(r["worker"] for r in ResultStore(tmp_path / "ray" / "results.sqlite").rows())


PROBE = '''
import os
from cgb.methods.base import Prediction, Trace


class EnvProbe:
    """Records, in its trace, where it runs and what a worker's environment holds."""

    name = "envprobe"

    def __init__(self, perception, **options):
        pass

    def run(self, env):
        t = Trace()
        from cgb import limits
        from cgb.perception import ratelimit

        bucket = limits.current().rate
        waited = ratelimit.wait_for(bucket, {"requests": 1}) if bucket is not None else None
        t.log("env", file=__file__, cuda=os.environ.get("CUDA_VISIBLE_DEVICES"),
              lp=os.environ.get("LP_NUM_THREADS"), omp=os.environ.get("OMP_NUM_THREADS"),
              rate=type(bucket).__name__, waited=waited)
        return Prediction(None, t)
'''


@pytest.mark.slow
def test_ray_actors_get_gpus_thread_settings_and_the_method_file(tmp_path, monkeypatch):
    """A remote node has neither the driver's folder nor the GPUs Ray hides from actors that do
    not declare them: the method file goes with the actors (moved away here after they start),
    and the run's rate limit lives in a named actor rather than the driver's run folder."""
    ray = pytest.importorskip("ray")
    from cgb.run.executors import RayExecutor, ray_env_vars

    monkeypatch.delenv("LP_NUM_THREADS", raising=False)
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    assert ray_env_vars(1) == {"OMP_NUM_THREADS": "1", "LP_NUM_THREADS": "1"}
    bench = make_bench(tmp_path / "bench")
    src = tmp_path / "mine"
    src.mkdir()
    (src / "probe.py").write_text(PROBE)
    method = f"{src / 'probe.py'}:EnvProbe"

    class MovesTheFileAway(RayExecutor):
        def _start(self, tasks):
            started = super()._start(tasks)
            src.rename(tmp_path / "gone")  # the actors hold their copy; the driver's path is gone
            return started

    ray.init(num_cpus=2, num_gpus=1, include_dashboard=False, log_to_driver=False,
             runtime_env={"env_vars": {"PYTHONPATH": ":".join(__import__("sys").path)}})
    try:
        with pytest.raises(ValueError, match="has 1 GPUs"):
            RayExecutor(1, gpus_per_worker=2)._actor_count()
        cfg = RunConfig(bench=bench, out=tmp_path / "ray", method=method, executor="ray",
                        perception_factory=FACTORY, workers=2, render_size=SIZE, gpus_per_worker=1, rpm=6000)
        o = run(cfg, executor=MovesTheFileAway(2, concurrency=2, gpus_per_worker=1), progress=False)
    finally:
        ray.shutdown()
    rows = ResultStore(tmp_path / "ray" / "results.sqlite").rows()
    assert (o.done, o.failed) == (6, 0), [r.get("error") for r in rows]
    assert {r["method"] for r in rows} == {method}  # rows keep the spec the run was started with
    events = [r["trace"]["events"][0] for r in rows]
    assert {e["cuda"] for e in events} == {"0"}  # one actor fits the one GPU; it sees it
    assert {(e["lp"], e["omp"]) for e in events} == {("1", "1")}
    assert {e["rate"] for e in events} == {"RayBucket"}  # --rpm: one named actor for every node
    assert all(e["waited"] is not None for e in events)  # its buckets answered
    assert all(not e["file"].startswith(str(tmp_path)) and e["file"].endswith("probe.py") for e in events)


def test_actor_settings_and_the_method_files_they_get(tmp_path, monkeypatch):
    from cgb.run.executors import method_sources, ray_env_vars
    from cgb.run.tasks import Task

    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    monkeypatch.setenv("LP_NUM_THREADS", "3")  # the user's value wins, as in local workers
    assert ray_env_vars(2) == {"OMP_NUM_THREADS": "1", "LP_NUM_THREADS": "3"}
    (tmp_path / "mine.py").write_text("import helper\n")
    (tmp_path / "helper.py").write_text("X = 1\n")
    (tmp_path / "data.bin").write_bytes(b"\0" * 10)
    spec = f"{tmp_path / 'mine.py'}:Mine"
    tasks = [Task(bench="b", sample={}, method=spec), Task(bench="b", sample={}, method="mcg")]
    names, files = method_sources(tasks)
    assert names == {spec: "mine.py"}
    assert files == {"helper.py": b"X = 1\n", "mine.py": b"import helper\n"}  # .py files only
    assert method_sources([Task(bench="b", sample={}, method="pkg.mod:Cls")]) == ({}, {})
