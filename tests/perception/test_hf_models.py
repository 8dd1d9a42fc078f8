"""GroundingDINO / SAM wrappers on tiny randomly initialised models (no downloads)."""

from __future__ import annotations

import os
import sys
from types import SimpleNamespace

import numpy as np
import pytest

os.environ["HF_HUB_OFFLINE"] = "1"
torch = pytest.importorskip("torch")
tf = pytest.importorskip("transformers")

from cgb.frame import Frame  # noqa: E402
from cgb.geometry import Intrinsics, Pose  # noqa: E402
from cgb.perception import hf_models as hf  # noqa: E402
from cgb.perception.base import Detector, Segmenter  # noqa: E402
from tests.perception.tiny_hf import VOCAB, tiny_gdino, tiny_sam  # noqa: E402

H, W = 72, 96


def make_frame(seed: int = 0) -> Frame:
    rng = np.random.default_rng(seed)
    k = Intrinsics.scannet().scaled(W, H)
    rgb = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
    return Frame(rgb, np.full((H, W), 2.0, np.float32), Pose.identity(), k)


@pytest.fixture(scope="module")
def gdino(tmp_path_factory):
    """(model, processor) of a tiny GroundingDINO with a BERT tokenizer from a small vocab file."""
    return tiny_gdino(tmp_path_factory.mktemp("gdino"))


@pytest.fixture(scope="module")
def sam():
    return tiny_sam()


# -- pure pre-/post-processing ------------------------------------------------


def test_grounding_text_and_phrase_tokens(gdino):
    _, proc = gdino
    text, spans = hf.grounding_text(["Chair", "tv. stand", "  table "])
    assert text == "chair. tv stand. table."
    assert [text[s:e] for s, e in spans] == ["chair", "tv stand", "table"]
    enc = proc.tokenizer([text], return_offsets_mapping=True)
    ids = enc["input_ids"][0]
    toks = hf.phrase_tokens(np.array(enc["offset_mapping"][0]), spans)
    assert [[VOCAB[ids[i]] for i in t] for t in toks] == [["chair"], ["tv", "stand"], ["table"]]
    # Truncation ([CLS] chair . tv [SEP]) keeps part of "tv stand" and nothing of "table".
    enc = proc.tokenizer([text], return_offsets_mapping=True, truncation=True, max_length=5)
    assert [len(t) for t in hf.phrase_tokens(np.array(enc["offset_mapping"][0]), spans)] == [1, 1, 0]


def test_grounding_postprocess_thresholds_labels_and_pixels():
    neg = -10.0
    logits = np.full((4, 8), neg)
    logits[0, 1] = 3.0  # "chair", p = 0.95
    logits[1, [3, 4]] = [0.0, -0.5]  # "tv stand", p = 0.5
    logits[2, 6] = -1.2  # "table", p = 0.23: above box, below text threshold
    logits[3, 0] = 5.0  # only the [CLS] token: matches no phrase
    logits[:, 7] = -np.inf  # padding
    boxes = np.array([[0.5, 0.5, 0.5, 0.5], [0.25, 0.25, 0.5, 0.5], [0.5, 0.5, 1.0, 1.0], [0.5, 0.5, 0.2, 0.2]])
    tokens = [np.array([1]), np.array([3, 4]), np.array([6])]
    det = hf.grounding_postprocess(logits, boxes, tokens, ["chair", "tv stand", "table"], (H, W))
    assert det.labels == ["chair", "tv stand"]
    np.testing.assert_allclose(det.scores, [1 / (1 + np.exp(-3.0)), 0.5], rtol=1e-6)
    # (cx, cy, w, h) normalised -> pixel-centre xyxy in a 96x72 frame, clipped to the image.
    np.testing.assert_allclose(det.xyxy[0], [23.5, 17.5, 71.5, 53.5])
    np.testing.assert_allclose(det.xyxy[1], [0.0, 0.0, 47.5, 35.5])
    looser = hf.grounding_postprocess(logits, boxes, tokens, ["chair", "tv stand", "table"], (H, W),
                                      text_threshold=0.2)
    assert looser.labels == ["chair", "tv stand", "table"]
    np.testing.assert_allclose(looser.xyxy[2], [0, 0, W - 1, H - 1])
    none = hf.grounding_postprocess(logits, boxes, tokens, ["chair", "tv stand", "table"], (H, W),
                                    box_threshold=0.99)
    assert len(none) == 0
    with pytest.raises(ValueError, match="do not match"):
        hf.grounding_postprocess(logits, boxes[:2], tokens, ["a", "b", "c"], (H, W))


# -- GroundingDINO end to end -----------------------------------------------------


def test_gdino_detect_on_a_tiny_model(gdino):
    model, proc = gdino
    det = hf.GroundingDinoDetector(model_obj=model, processor=proc, box_threshold=0.0, text_threshold=0.0)
    assert isinstance(det, Detector) and det.name.startswith("gdino:")
    out = det.detect(make_frame(), ["chair", "table", "chair"])
    assert 0 < len(out) <= 12
    assert set(out.labels) <= {"chair", "table"}
    assert np.all(out.xyxy[:, [0, 2]] >= 0) and np.all(out.xyxy[:, [0, 2]] <= W - 1)
    assert np.all(out.xyxy[:, [1, 3]] >= 0) and np.all(out.xyxy[:, [1, 3]] <= H - 1)
    assert np.all(np.diff(out.scores) <= 0)
    strict = hf.GroundingDinoDetector(model_obj=model, processor=proc, box_threshold=1.0)
    assert len(strict.detect(make_frame(), ["chair"])) == 0
    assert len(det.detect(make_frame(), [])) == 0


class FakeDino(torch.nn.Module):
    """Returns fixed outputs and records what the wrapper fed it."""

    def __init__(self) -> None:
        super().__init__()
        self.w = torch.nn.Parameter(torch.zeros(1))
        self.config = SimpleNamespace(max_text_len=32)
        self.seen: dict = {}

    def forward(self, **inputs):
        self.seen = inputs
        t = inputs["input_ids"].shape[1]
        logits = torch.full((1, 2, 32), -10.0)
        logits[0, 0, 3] = 4.0  # token 3 = "table" in "chair. table."
        logits[0, 1, 1] = 4.0  # token 1 = "chair"
        logits[:, :, t:] = -float("inf")
        boxes = torch.tensor([[[0.5, 0.5, 0.2, 0.4], [0.1, 0.9, 0.2, 0.2]]])
        return SimpleNamespace(logits=logits, pred_boxes=boxes)


def test_gdino_maps_boxes_to_the_frame_size_and_labels_to_phrases(gdino):
    _, proc = gdino
    fake = FakeDino()
    det = hf.GroundingDinoDetector(model_obj=fake, processor=proc)
    out = det.detect(make_frame(), ["Chair", "table"])
    assert set(fake.seen) >= {"input_ids", "attention_mask", "pixel_values", "pixel_mask"}
    assert fake.seen["pixel_values"].shape[-2:] != (H, W)  # the processor resized the image
    assert out.labels == ["table", "Chair"]
    np.testing.assert_allclose(out.xyxy[0], [0.4 * W - 0.5, 0.3 * H - 0.5, 0.6 * W - 0.5, 0.7 * H - 0.5], rtol=1e-5)


def test_gdino_loads_from_a_local_folder_once(gdino, tmp_path):
    model, proc = gdino
    model.save_pretrained(tmp_path)
    proc.save_pretrained(tmp_path)
    a = hf.GroundingDinoDetector(str(tmp_path), device="cpu", box_threshold=0.0, text_threshold=0.0)
    out = a.detect(make_frame(), ["lamp"])
    assert len(out) > 0 and set(out.labels) == {"lamp"}
    b = hf.GroundingDinoDetector(str(tmp_path), device="cpu")
    b.detect(make_frame(), ["lamp"])
    assert b._net is a._net  # loaded once per process
    with pytest.raises(hf.HFBackendError, match="cannot load gdino"):
        hf.GroundingDinoDetector(str(tmp_path / "missing"), device="cpu").detect(make_frame(), ["lamp"])


@pytest.mark.parametrize("kind", ["gdino", "sam"])
def test_concurrent_episodes_load_one_copy_per_process(kind, gdino, sam, tmp_path, monkeypatch):
    """K episodes in flight that all need the model load it once; the others wait for that copy."""
    import threading
    import time

    model, proc = gdino if kind == "gdino" else sam
    model.save_pretrained(tmp_path)
    proc.save_pretrained(tmp_path)
    monkeypatch.setattr(hf, "_LOADED", {})
    cls = tf.AutoModelForZeroShotObjectDetection if kind == "gdino" else tf.SamModel
    real = cls.from_pretrained.__func__
    loads = []

    def slow_load(klass, *args, **kwargs):
        loads.append(threading.get_ident())
        time.sleep(0.3)  # a slow disk or a big checkpoint: every thread arrives while it loads
        return real(klass, *args, **kwargs)

    monkeypatch.setattr(cls, "from_pretrained", classmethod(slow_load))
    k = 6
    start = threading.Barrier(k)
    nets = [None] * k

    def episode(i):
        backend = (hf.GroundingDinoDetector(str(tmp_path), device="cpu") if kind == "gdino"
                   else hf.SamSegmenter(str(tmp_path), device="cpu"))
        start.wait()
        nets[i] = backend._ready()[0]

    threads = [threading.Thread(target=episode, args=(i,)) for i in range(k)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(loads) == 1
    assert all(n is nets[0] for n in nets) and nets[0] is not None


# -- SAM ---------------------------------------------------------------------------


def test_sam_segment_shape_and_embedding_cache(sam):
    model, proc = sam
    seg = hf.SamSegmenter(model_obj=model, processor=proc)
    assert isinstance(seg, Segmenter) and seg.name.startswith("sam:")
    calls = []
    orig = model.get_image_embeddings

    def counting(pixel_values):
        calls.append(tuple(pixel_values.shape))
        return orig(pixel_values)

    model.get_image_embeddings = counting
    try:
        frame = make_frame()
        m1 = seg.segment(frame, np.array([10, 10, 50, 40]), np.array([30, 25]))
        m2 = seg.segment(frame, np.array([40, 20, 90, 70]))
        assert m1.shape == (H, W) and m1.dtype == bool and m2.shape == (H, W)
        assert calls == [(1, 3, 64, 64)]  # one encoding for two prompts on the same frame
        seg.segment(make_frame(seed=1), np.array([0, 0, 20, 20]))
        assert len(calls) == 2
    finally:
        del model.get_image_embeddings
    with pytest.raises(ValueError, match="box must be 4"):
        seg.segment(frame, np.array([1, 2, 3]))


def test_sam_picks_the_mask_with_the_best_predicted_iou(sam, monkeypatch):
    model, proc = sam
    seg = hf.SamSegmenter(model_obj=model, processor=proc)
    masks = torch.full((1, 1, 3, 16, 16), -5.0)
    masks[0, 0, 0, :8] = 5.0  # top half
    masks[0, 0, 1, :, :8] = 5.0  # left half (best)
    masks[0, 0, 2] = 5.0  # everything
    scores = torch.tensor([[[0.2, 0.9, 0.5]]])
    orig_forward = model.forward

    def fake_forward(*args, **kwargs):
        orig_forward(*args, **kwargs)  # the real call must accept our inputs
        return SimpleNamespace(pred_masks=masks, iou_scores=scores)

    monkeypatch.setattr(model, "forward", fake_forward)
    m = seg.segment(make_frame(), np.array([0, 0, 95, 71]))
    # Left half of the 64x64 padded input = columns < 48 of the 96 px wide frame, all rows.
    assert m[:, :46].all() and not m[:, 50:].any()


# -- missing dependencies -----------------------------------------------------------


def test_missing_torch_gives_the_install_hint(monkeypatch):
    monkeypatch.setitem(sys.modules, "torch", None)
    with pytest.raises(hf.HFBackendError, match=r"pip install -e \.\[hf\]"):
        hf.GroundingDinoDetector("x").detect(make_frame(), ["chair"])
    with pytest.raises(hf.HFBackendError, match=r"pip install -e \.\[hf\]"):
        hf.SamSegmenter("x").segment(make_frame(), np.array([0, 0, 5, 5]))
