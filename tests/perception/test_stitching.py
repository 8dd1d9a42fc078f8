"""Stitching layouts for 1..200 views, id labels, marks and the reference box."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from cgb.geometry import Intrinsics
from cgb.perception.stitching import (
    annotate_boxes,
    draw_reference_box,
    grid_for,
    plan_layout,
    shrink_to,
    stitch,
    to_image,
)
from tests.perception.question_samples import detections, make_frames


@pytest.mark.parametrize("n", range(1, 201))
def test_layout_for_n_views(n: int) -> None:
    plan = plan_layout(n)
    assert 1 <= len(plan) <= 6
    assert sum(k for k, _, _ in plan) == n
    ks = [k for k, _, _ in plan]
    assert max(ks) - min(ks) <= 1  # views spread evenly
    rows, cols = grid_for(n)
    for k, r, c in plan:
        assert r * c >= k > (r - 1) * c  # no empty row
        assert r <= rows and c <= cols


@pytest.mark.parametrize(
    ("n", "grid"),
    [(1, (4, 1)), (24, (4, 1)), (25, (2, 4)), (48, (2, 4)), (49, (8, 2)), (96, (8, 2)), (97, (9, 3)), (162, (9, 3))],
)
def test_vlm_grounder_grids(n: int, grid: tuple[int, int]) -> None:
    assert grid_for(n) == grid


def test_beyond_162_grows_tiles() -> None:
    rows, cols = grid_for(200)
    assert rows * cols >= 34
    assert len(plan_layout(1000)) == 6
    assert len(plan_layout(30, max_images=2)) == 2


def _label_colour_ids(images: list[Image.Image]) -> int:
    return sum(int((np.asarray(im) == 0).all(axis=2).sum() > 0) for im in images)


@pytest.mark.parametrize("n", [1, 3, 5, 24, 30, 48, 60, 100, 163, 200])
def test_stitch_sizes_and_ids(n: int) -> None:
    frames = make_frames(1, seed=n) * n  # one frame repeated: cheap
    ids = list(range(100, 100 + n))
    out = stitch(frames, ids, long_side=512)
    assert 1 <= len(out) <= 6
    plan = plan_layout(n, aspect=96 / 72)
    assert len(out) == len(plan)
    for im, (_k, rows, cols) in zip(out, plan, strict=True):
        assert max(im.size) <= max(512, 96 * max(rows, cols))
        assert im.mode == "RGB"
    assert _label_colour_ids(out) == len(out)  # every image carries black label boxes


def test_stitch_shrinks_to_long_side_and_never_enlarges() -> None:
    big = make_frames(8, intrinsics=Intrinsics.scannet().scaled(648, 484))
    out = stitch(big, list(range(8)), long_side=600)
    assert all(590 <= max(im.size) <= 600 for im in out)
    small = stitch(make_frames(1), [1], long_side=2048)
    assert small[0].size == (96, 72)


def test_each_id_drawn_once_in_its_tile() -> None:
    # Blank frames: the only non-white pixels come from the labels, one per tile, in tile corners.
    white = np.full((72, 96, 3), 255, np.uint8)
    out = stitch([white] * 10, list(range(10)), long_side=4096)
    plan = plan_layout(10, aspect=96 / 72)
    for im, (k, rows, cols) in zip(out, plan, strict=True):
        a = np.asarray(im)
        dark = (a < 128).all(axis=2)
        th, tw = a.shape[0] // rows, a.shape[1] // cols
        for j in range(rows * cols):
            r, c = divmod(j, cols)
            tile = dark[r * th:(r + 1) * th, c * tw:(c + 1) * tw]
            if j < k:
                ys, xs = np.nonzero(tile)
                assert len(ys) > 0
                assert ys.max() < th / 2 and xs.max() < tw / 2  # label in the upper-left corner
            else:
                assert not tile.any()


def test_label_text_differs_by_id() -> None:
    white = np.full((72, 96, 3), 255, np.uint8)
    a = np.asarray(stitch([white], [1])[0])
    b = np.asarray(stitch([white], [88])[0])
    assert not np.array_equal(a, b)


def test_stitch_rejects_mismatch_and_bad_arrays() -> None:
    with pytest.raises(ValueError, match="ids"):
        stitch(make_frames(2), [1])
    with pytest.raises(ValueError, match="uint8"):
        to_image(np.zeros((4, 4, 3), np.float32))
    assert stitch([], []) == []


def test_mixed_sizes_fit_inside_tiles() -> None:
    frames = [np.zeros((72, 96, 3), np.uint8), np.zeros((40, 100, 3), np.uint8), Image.new("RGB", (30, 60))]
    out = stitch(frames, [1, 2, 3])
    assert len(out) == 1 and out[0].size == (96, 216)


def test_annotate_boxes_marks_at_centres() -> None:
    white = np.full((120, 160, 3), 255, np.uint8)
    det = detections(3)
    img = np.asarray(annotate_boxes(white, det, outlines=False))
    dark = (img < 64).all(axis=2)
    for cu, cv in det.centers:
        assert dark[int(cv), int(cu) - 6:int(cu) + 7].any()
    assert dark[100:, :].sum() == 0  # nothing outside the marks
    outlined = np.asarray(annotate_boxes(white, det, marks=False))
    assert (outlined != 255).any(axis=2).sum() > (img != 255).any(axis=2).sum()
    with pytest.raises(ValueError):
        annotate_boxes(white, det, labels=[1])


def test_reference_box_green_and_red_label() -> None:
    img = np.asarray(draw_reference_box(np.zeros((120, 160, 3), np.uint8), [40, 50, 120, 100]))
    green = (img[..., 1] > 200) & (img[..., 0] < 50) & (img[..., 2] < 50)
    red = (img[..., 0] > 200) & (img[..., 1] < 50)
    assert green[50, 60] and green[75, 40] and not green[75, 80]
    assert red[:40, :60].any()


def test_shrink_to() -> None:
    assert shrink_to(np.zeros((968, 1296, 3), np.uint8), 2048).size == (1296, 968)
    assert shrink_to(np.zeros((968, 1296, 3), np.uint8), 648).size == (648, 484)


@pytest.mark.parametrize(("n", "long_side", "first_id"), [(1, 1024, 1000), (7, 1024, 1000), (30, 1024, 1000),
                                                          (50, 1024, 1000), (110, 1024, 1000), (170, 1024, 1000),
                                                          (162, 512, 100000), (200, 400, 123456)])
def test_every_tile_shows_exactly_its_id(n: int, long_side: int, first_id: int) -> None:
    """Each tile equals a white tile with only its own id drawn: ids appear once each, in order."""
    from PIL import ImageDraw

    from cgb.perception.stitching import _label

    white = np.full((72, 96, 3), 255, np.uint8)
    ids = [first_id + 7 * i for i in range(n)]
    out = stitch([white] * n, ids, long_side=long_side)
    plan = plan_layout(n, aspect=96 / 72)
    start = 0
    for im, (k, rows, cols) in zip(out, plan, strict=True):
        a = np.asarray(im)
        th, tw = a.shape[0] // rows, a.shape[1] // cols
        for j in range(k):
            r, c = divmod(j, cols)
            ref = Image.new("RGB", (tw, th), (255, 255, 255))
            longest = max(len(str(i)) for i in ids[start:start + k])
            size = max(8, min(int(th * 0.16), int(0.8 * tw / (0.6 * longest))))
            _label(ImageDraw.Draw(ref), (0, 0), str(ids[start + j]), size)
            assert np.array_equal(a[r * th:(r + 1) * th, c * tw:(c + 1) * tw], np.asarray(ref)), (start + j)
        start += k
    assert start == n
