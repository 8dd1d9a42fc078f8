"""Change-aware maps and the side-by-side gallery."""

from __future__ import annotations

import itertools

import pytest

from cgb.report.html import write_html
from cgb.report.plots import place_labels, plot_maps, plot_topdown, wilson
from cgb.report.tables import build_tables, load_run, summaries
from cgb.run.runner import RunConfig, run
from cgb.scenes import load_root
from tests.faults import png_writes_fill_the_disk
from tests.run.benchfix import FACTORY, SIZE, make_bench


def _overlap(a, b) -> bool:
    return not (a[2] <= b[0] or a[0] >= b[2] or a[3] <= b[1] or a[1] >= b[3])


def test_labels_never_overlap_even_when_their_anchors_coincide():
    anchors = [(0.0, 0.0)] * 6 + [(0.05, 0.02)] * 4
    sizes = [(0.5, 0.1)] * 10
    spots = place_labels(anchors, sizes, step=0.1)
    boxes = [(x - w / 2, y - h / 2, x + w / 2, y + h / 2) for (x, y), (w, h) in
             ((s, z) for s, z in zip(spots, sizes, strict=True) if s is not None)]
    assert len(boxes) >= 8
    assert not any(_overlap(a, b) for a, b in itertools.combinations(boxes, 2))
    assert spots[0] == (0.0, 0.0)  # the first label sits on its anchor


def test_wilson_interval():
    lo, hi = wilson(5, 10)
    assert lo == pytest.approx(0.2366, abs=1e-3) and hi == pytest.approx(0.7634, abs=1e-3)
    assert wilson(0, 0) == (0.0, 0.0) and wilson(10, 10)[1] == 1.0


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("maps")
    bench = make_bench(tmp / "bench")
    outs = []
    for method, opts in (("lookaround", {"views": 6}), ("tests.run.benchfix:SequenceWalker", {})):
        out = tmp / method.split(":")[-1]
        run(RunConfig(bench=bench, out=out, method=method, method_options=opts, perception_factory=FACTORY,
                      workers=0, render_size=SIZE, limit=2), progress=False)
        outs.append(out)
    return bench, outs


def test_map_shows_the_target_then_and_now_anchors_and_distractors(two_runs, tmp_path, monkeypatch):
    bench, outs = two_runs
    (history,) = load_root(bench / "root")
    row = load_run(outs[0]).rows[0]
    sample = {"target_id": 11, "anchor_ids": [10], "distractor_ids": [12]}
    drawn: list[str] = []
    import matplotlib.axes

    real_text = matplotlib.axes.Axes.text
    monkeypatch.setattr(matplotlib.axes.Axes, "text",
                        lambda self, x, y, s, *a, **k: drawn.append(s) or real_text(self, x, y, s, *a, **k))
    path = plot_topdown(history.reference, row, tmp_path / "m.png", sample=sample, previous=history.rescans[0])
    assert path.stat().st_size > 10_000
    assert "target: chair" in drawn and "anchor: table" in drawn and "distractor: chair" in drawn


def test_gallery_shows_each_sample_for_every_method(two_runs, tmp_path):
    _, outs = two_runs
    data = [load_run(o) for o in outs]
    items = summaries(data)
    page = write_html(items, data, tmp_path / "rep", build_tables(items), episodes=1).read_text()
    side = page.split('<div class="side">', 1)[1].split('<div class="ep">', 1)[0]
    assert side.count('<div class="method">') == 2
    assert "lookaround" in side and "walker" in side
    assert "target now (green), in S_p (dashed green)" in side
    assert "Provenance" in page and "best in its column" in page


def test_a_map_that_cannot_be_written_is_an_error_naming_it_not_an_unreadable_scene(two_runs, tmp_path,
                                                                                   monkeypatch):
    _, outs = two_runs
    png_writes_fill_the_disk(monkeypatch)
    data = load_run(outs[0])
    name = f"{data.rows[0]['method']}_{data.rows[0]['sample_id']}.png".replace("/", "_").replace(":", "_")
    with pytest.raises(OSError) as e:
        plot_maps(data, tmp_path / "maps", count=1)
    assert e.value.filename == str(tmp_path / "maps" / name) and "No space left" in str(e.value)
    assert list((tmp_path / "maps").iterdir()) == []


def test_a_gallery_map_that_cannot_be_written_fails_the_page_naming_it(two_runs, tmp_path, monkeypatch):
    # An unreadable scene gives "(no map: ...)" on the page; a full disk is not the scene's fault.
    _, outs = two_runs
    data = [load_run(o) for o in outs]
    items = summaries(data)
    png_writes_fill_the_disk(monkeypatch)
    with pytest.raises(OSError) as e:
        write_html(items, data, tmp_path / "rep", build_tables(items), episodes=1)
    assert "No space left" in str(e.value)
    assert e.value.filename.startswith(str(tmp_path / "rep")) and e.value.filename.endswith(".png")
    assert not (tmp_path / "rep" / "index.html").exists()
