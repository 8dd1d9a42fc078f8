"""The agents' shared opening (``cgb.methods.context.open_context``) and typed questions."""

from __future__ import annotations

from cgb.methods.base import Trace
from cgb.methods.cag.agent import ChangeAwareGrounder
from cgb.methods.context import open_context
from cgb.methods.grounder import GrounderConfig
from cgb.methods.mcg.agent import MemChangingGrounder
from cgb.perception.questions import ClassificationAnswer, QueryClassification
from tests.methods.fakes import FakeEnv, ScriptedVLM, base_script, perception


def test_the_opening_analyses_remembers_maps_and_classifies():
    vlm = ScriptedVLM(base_script(relation="closest", verifiable=False, direction="near"))
    env = FakeEnv(n_memory=6)
    trace = Trace()
    ep = open_context(env, perception(vlm), GrounderConfig(max_tries=2), trace, scan_batch=4)
    assert ep is not None and vlm.kinds() == ["query_analysis", "query_classification", "relation_parsing"]
    assert ep.memory == env.memory and ep.target_class == "cup" and ep.anchor_class == "table"
    assert ep.verifiable is False and ep.direction == "near" and ep.scan_batch == 4
    assert ep.grounder.max_tries == 2 and set(trace.timings) >= {"query_analysis", "relation_parsing"}
    answer = ep.ask(QueryClassification(query=env.query), "again")  # typed: the question's own answer
    assert isinstance(answer, ClassificationAnswer) and answer.verifiable is False


def test_memory_in_memorys_place_is_taken_after_the_analysis():
    vlm = ScriptedVLM(base_script())
    env = FakeEnv()
    order = []

    def views():
        order.append(list(vlm.kinds()))
        return [env.observe(env.start_pose)]

    ep = open_context(env, perception(vlm), GrounderConfig(), Trace(), scan_batch=5, memory=views)
    assert ep is not None and order == [["query_analysis"]] and ep.memory == env.observations


def test_no_target_class_no_context():
    script = {**base_script(), "query_analysis": lambda q: {"target_class": "", "anchor_classes": []}}
    vlm = ScriptedVLM(script)
    assert open_context(FakeEnv(), perception(vlm), GrounderConfig(), Trace(), scan_batch=5) is None
    assert vlm.kinds() == ["query_analysis"]


def test_both_agents_open_with_it_under_their_own_config(monkeypatch):
    import cgb.methods.cag.agent as cag
    import cgb.methods.mcg.agent as mcg

    seen = []

    def spy(env, perception, grounder, trace, *, scan_batch, memory=None):
        seen.append((grounder, scan_batch, memory is None))
        return None

    monkeypatch.setattr(mcg, "open_context", spy)
    monkeypatch.setattr(cag, "open_context", spy)
    vlm = ScriptedVLM(base_script())
    m = MemChangingGrounder(perception(vlm), oss_early_stop_every=3, max_tries=4)
    c = ChangeAwareGrounder(perception(vlm), scan_batch=7, max_tries=2)
    assert m.run(FakeEnv()).box is None and c.run(FakeEnv()).box is None
    assert seen == [(m.cfg.grounder, 3, True), (c.cfg.grounder, 7, True)]
    assert not hasattr(c.cfg, "oss_early_stop_every")  # CAG's own config, not MCG's
