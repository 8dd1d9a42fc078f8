from __future__ import annotations

import pytest

from cgb.eval.runner import RunConfig, run
from cgb.eval.store import ResultStore
from tests.eval.benchfix import FACTORY, SIZE, make_bench


@pytest.mark.slow
def test_ray_executor_runs_the_same_task_function(tmp_path):
    ray = pytest.importorskip("ray")
    from cgb.eval.executors import InlineExecutor, RayExecutor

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
