"""The Python API: load a benchmark, drive an episode by hand, evaluate a method into a results table."""

from __future__ import annotations

from pathlib import Path

import pytest

import cgb
from cgb.methods.base import Prediction, Trace
from tests.run.benchfix import make_bench


class TwoLooks:
    """A user's method: looks twice, answers nothing."""

    name = "twolooks"
    title = "Two Looks"

    def __init__(self, perception, turn: float = 0.5) -> None:
        self.turn = turn

    def run(self, env):
        env.observe(env.start_pose)
        env.observe(env.start_pose.yawed(self.turn))
        return Prediction(None, Trace())


@pytest.fixture(scope="module")
def bench(tmp_path_factory) -> cgb.Benchmark:
    return cgb.load_benchmark(make_bench(tmp_path_factory.mktemp("api")))


def test_benchmark_and_a_hand_driven_episode(bench):
    assert len(bench.samples) == 6 and bench.samples[0].utterance == "the chair closest to the table"
    env = bench.make_env("s0000", perception="oracle/none")
    frame = env.observe(env.start_pose.yawed(1.2))
    assert frame.truth is None  # sealed, as in `cgb run`
    dets = env.perception.detector.detect(frame, ["chair"])
    assert len(dets.xyxy) == 1 and env.perception.name == "oracle/none"
    env.submit(bench.sample("s0000").gt_box)
    score = bench.score(env)
    assert score["iou"] == pytest.approx(1.0) and score["acc25"] and score["actions"] == 1
    with pytest.raises(KeyError, match="no sample"):
        bench.make_env("nope")
    with pytest.raises(FileNotFoundError, match="manifest"):
        cgb.load_benchmark(Path(bench.path) / "nowhere")


def test_score_of_a_hand_driven_episode_uses_the_box_numbers(bench):
    from tests.run.benchfix import DuckBox, LyingBox

    gt = bench.sample("s0000").gt_box
    env = bench.make_env("s0000")
    env.submit(LyingBox(gt.center, [1e4, 1e4, 1e4]))  # reports a volume of 1e-9 m^3
    score = bench.score(env)
    assert score["iou"] == pytest.approx(gt.volume / 1e12) and not score["acc25"]
    from cgb.geometry import InvalidBox

    with pytest.raises(InvalidBox, match="not a cgb.geometry.Box3D"):
        bench.make_env("s0000").submit(DuckBox())


def test_evaluate_a_user_class_into_a_table(bench, tmp_path):
    res = cgb.evaluate(TwoLooks, bench, limit=4, out=tmp_path / "run", method_options={"turn": 0.3})
    assert len(res) == 4 and {r["status"] for r in res} == {"ok"}
    assert {r["name"] for r in res} == {"twolooks"} and res[0]["title"] == "Two Looks"
    assert all(r["actions"] == 2 and r["rot_s"] == pytest.approx(0.3) for r in res)
    s = res.summary()
    assert s["n"] == 4 and s["display"] == "Two Looks (twolooks) [turn=0.3]" and s["cost"]["C_a"]["per_sample"] == 2
    # Resumable: the same call on the same folder reuses the rows.
    again = cgb.evaluate(TwoLooks, bench, limit=4, out=tmp_path / "run", method_options={"turn": 0.3})
    assert [r["sample_id"] for r in again] == [r["sample_id"] for r in res]
    pd = pytest.importorskip("pandas")
    df = res.to_pandas()
    assert isinstance(df, pd.DataFrame) and len(df) == 4 and df["actions"].eq(2).all()
    assert pd.DataFrame(res).shape == df.shape  # the table itself is pandas-friendly


def test_evaluate_checks_the_setup_first(bench):
    from cgb.run.preflight import PreflightError

    class Nameless:
        def __init__(self, perception):
            pass

    with pytest.raises(ValueError, match="inside a function"):
        cgb.evaluate(Nameless, bench, limit=1)
    with pytest.raises(PreflightError, match="unknown method"):
        cgb.evaluate("nosuch", bench, limit=1)
