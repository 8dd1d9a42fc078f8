"""Runs see a benchmark's own category table (``cgb build --categories``), not the default one."""

from __future__ import annotations

from cgb.run import episode
from tests.benchmark.bench_layouts import living_room, scene_of


def test_labels_follow_the_benchmark_table(tmp_path):
    scene = scene_of(living_room("r"))
    assert episode.bench_table(str(tmp_path)) is None
    assert episode.scene_labels(scene, "r")["r"][3] == "chair"
    bench = tmp_path / "bench"
    bench.mkdir()
    (bench / "categories.tsv").write_text("Label\tcategory\nchair\tseat\nsofa\tseat\n", encoding="utf-8")
    table = episode.bench_table(str(bench))
    labels = episode.scene_labels(scene, "r", table=table)["r"]
    assert labels[3] == labels[6] == "seat" and labels[1] == "unknown"
