"""The oracle's per-frame numbers against a pixel-by-pixel reading of their definitions.

``cgb.perception.oracle.evidence`` computes outlines, boxes and contacts with whole-image
array operations; here each number is counted by visiting every pixel and each of its
right and lower neighbours, on small images with blocks, noise, touching and nested masks.
"""

from __future__ import annotations

import numpy as np
import pytest

from cgb.frame import Frame
from cgb.geometry import Intrinsics, Pose
from cgb.perception.oracle import evidence as ev

RNG = np.random.default_rng(7)  # fixed: the images are the same in every run


def _blocks(h: int, w: int, n: int) -> np.ndarray:
    truth = np.zeros((h, w), np.int32)
    for i in range(1, n + 1):
        v, u = RNG.integers(0, h), RNG.integers(0, w)
        truth[v : v + RNG.integers(1, h + 1), u : u + RNG.integers(1, w + 1)] = i
    return truth


def _images() -> list[tuple[str, np.ndarray]]:
    nested = np.zeros((20, 24), np.int32)
    nested[2:18, 3:21] = 1
    nested[6:12, 8:14] = 2  # inside 1
    nested[0, :] = 3  # along the top border
    return [
        ("blocks", _blocks(30, 40, 6)),
        ("noise", RNG.integers(0, 4, (18, 22)).astype(np.int32)),
        ("nested", nested),
        ("one-object", np.ones((16, 20), np.int32)),
        ("stripes", np.repeat(np.arange(5, dtype=np.int32)[:, None], 24, axis=1).repeat(4, axis=0)),
        ("one-column", _blocks(40, 1, 3)),
        ("one-row", _blocks(1, 50, 3)),
    ]


def _frame(truth: np.ndarray) -> Frame:
    h, w = truth.shape
    depth = (1.0 + 0.3 * truth + RNG.uniform(0.0, 0.12, truth.shape)).astype(np.float32)
    depth[RNG.random(truth.shape) < 0.05] = 0.0  # holes
    rgb = RNG.integers(0, 256, (h, w, 3)).astype(np.uint8)
    k = Intrinsics(fx=20.0, fy=20.0, cx=w / 2, cy=h / 2, width=w, height=h)
    return Frame(rgb, depth, Pose.identity(), k, truth)


def _reference(f: Frame) -> dict:
    """Every number, one pixel pair at a time."""
    t, d = f.truth, f.depth.astype(np.float64)
    lum = (f.rgb.astype(np.float32) @ (np.array([0.299, 0.587, 0.114], np.float32) / 255.0)).astype(np.float64)
    h, w = t.shape
    out: dict = {}

    def obj(i: int) -> dict:
        return out.setdefault(i, {"pixels": 0, "box": [w, h, -1, -1], "total": 0, "border": 0, "occl": 0,
                                  "own": 0, "step": 0.0})

    contact: dict[tuple[int, int], int] = {}
    for v in range(h):
        for u in range(w):
            o = obj(int(t[v, u]))
            o["pixels"] += 1
            b = o["box"]
            b[0], b[1], b[2], b[3] = min(b[0], u), min(b[1], v), max(b[2], u), max(b[3], v)
            edges = (v == 0) + (v == h - 1) + (u == 0) + (u == w - 1)  # a corner counts twice
            o["border"] += edges
            o["total"] += edges
            for dv, du in ((1, 0), (0, 1)):
                v2, u2 = v + dv, u + du
                if v2 >= h or u2 >= w or t[v2, u2] == t[v, u]:
                    continue
                for a, b2 in (((v, u), (v2, u2)), ((v2, u2), (v, u))):  # each side of the edge
                    me, other = int(t[a]), int(t[b2])
                    m = obj(me)
                    m["total"] += 1
                    dm, do = d[a], d[b2]
                    if do > 0 and dm > 0 and do < dm - ev.OCCLUSION_DEPTH_M:
                        m["occl"] += 1
                    else:
                        m["own"] += 1
                        m["step"] += abs(lum[a] - lum[b2])
                    if dm > 0 and do > 0 and abs(dm - do) <= ev.CONTACT_DEPTH_M:
                        contact[(me, other)] = contact.get((me, other), 0) + 1
    return {"objects": out, "contact": contact}


@pytest.mark.parametrize("name,truth", _images(), ids=[n for n, _ in _images()])
def test_numbers_match_a_pixel_by_pixel_count(name, truth):
    f = _frame(truth)
    got = ev._compute(f)
    want = _reference(f)
    ids = {i for i, o in want["objects"].items() if i != 0 and o["pixels"] >= ev.MIN_PIXELS}
    assert set(got.seen) == ids
    for i in ids:
        s, o = got.seen[i], want["objects"][i]
        t = max(1, o["total"])
        assert s.pixels == o["pixels"]
        assert s.bbox == tuple(o["box"])
        assert s.truncation == pytest.approx(o["border"] / t)
        assert s.occlusion == pytest.approx(o["occl"] / t)
        assert s.contrast == pytest.approx(o["step"] / o["own"] if o["own"] else 0.0, rel=1e-5)
    assert got.contact == {k: c for k, c in want["contact"].items() if k[0] in ids and k[1] in ids}


def test_boxes_of_masks_that_wrap_around_rows():
    truth = np.zeros((4, 5), np.int32)
    truth[0, 3:] = 1  # ends one row ...
    truth[1, :2] = 1  # ... and the next row starts with the same id: two runs, not one
    truth[3, 4] = 2
    changes = ev._neighbours(truth.ravel(), 5, 1)
    assert ev._boxes(truth.ravel(), 5, changes, [1, 2]) == {1: (0, 0, 4, 1), 2: (4, 3, 4, 3)}
