"""GroundingDINO (open-vocabulary boxes) and SAM (promptable masks) through ``transformers``.

Optional extra ``[hf]`` (torch + transformers); both are imported on first
use, with the install line in the error when they are missing. Weights come
from a local folder or a hub id (``from_pretrained``), are loaded lazily on
the first call and kept once per process and device, so building a
``Perception`` per sample costs nothing. The load holds a lock per (kind,
model, device): K episodes in flight that need the same model at once load one
copy, the others wait for it. CUDA is used when available.

Coordinates: boxes are [x0, y0, x1, y1] in the frame's pixels with integer
values at pixel centres (``Detections2D``); the models' continuous image
coordinates (edges at 0 and W) are shifted by half a pixel.
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict
from pathlib import Path
from typing import Any

import numpy as np

from cgb.frame import Frame
from cgb.perception.detections import Detections2D

HF_HINT = "pip install -e .[hf]"
_LOADED: dict[tuple[str, str, str], tuple[Any, Any]] = {}
_LOCKS: dict[tuple[str, str, str], threading.Lock] = {}
_LOCKS_LOCK = threading.Lock()


class HFBackendError(RuntimeError):
    """The HF backend cannot run: missing packages or a model that does not load."""


def _torch() -> Any:
    try:
        import torch
        import transformers  # noqa: F401 - checked together: both are needed
    except ImportError as exc:
        raise HFBackendError(f"GroundingDINO/SAM need torch and transformers: {HF_HINT} ({exc})") from exc
    return torch


def resolve_device(device: str | None = None) -> str:
    """``device`` as given, else ``cuda`` when available, else ``cpu``."""
    if device:
        return str(device)
    return "cuda" if _torch().cuda.is_available() else "cpu"


def _load(kind: str, model: str, device: str) -> tuple[Any, Any]:
    """(model, processor) for ``kind`` in {gdino, sam}, loaded once per process (thread-safe)."""
    key = (kind, model, device)
    if key in _LOADED:
        return _LOADED[key]
    with _LOCKS_LOCK:
        lock = _LOCKS.setdefault(key, threading.Lock())
    with lock:  # a second thread waits here for the first one's copy instead of loading its own
        if key not in _LOADED:
            _LOADED[key] = _load_now(kind, model, device)
        return _LOADED[key]


def _load_now(kind: str, model: str, device: str) -> tuple[Any, Any]:
    _torch()
    import transformers as tf

    local = Path(model).expanduser()
    src = str(local) if local.exists() else model
    try:
        if kind == "gdino":
            processor = tf.AutoProcessor.from_pretrained(src)
            net = tf.AutoModelForZeroShotObjectDetection.from_pretrained(src)
        else:
            processor = tf.SamProcessor.from_pretrained(src)
            net = tf.SamModel.from_pretrained(src)
    except (OSError, ValueError) as exc:
        raise HFBackendError(f"cannot load {kind} model {model!r} (a local folder or a hub id): {exc}") from exc
    return net.to(device).eval(), processor


# -- GroundingDINO -----------------------------------------------------------------


def grounding_text(phrases: list[str]) -> tuple[str, list[tuple[int, int]]]:
    """GroundingDINO's caption "a. b." for ``phrases`` and each phrase's (start, end) characters.

    Phrases are lower-cased and stripped; dots inside a phrase (the caption's
    separator) become spaces.
    """
    parts, spans, pos = [], [], 0
    for p in phrases:
        clean = " ".join(str(p).lower().replace(".", " ").split())
        spans.append((pos, pos + len(clean)))
        parts.append(clean + ".")
        pos += len(clean) + 2  # ". "
    return " ".join(parts), spans


def phrase_tokens(offsets: np.ndarray, spans: list[tuple[int, int]]) -> list[np.ndarray]:
    """Token indices of each character span, from a tokenizer's (T, 2) offset mapping.

    Special tokens have empty offsets and belong to no phrase; truncation
    (captions longer than the model's ``max_text_len``) leaves a phrase only
    its surviving tokens, or none (then it is never detected).
    """
    off = np.asarray(offsets).reshape(-1, 2)
    real = off[:, 1] > off[:, 0]
    return [np.nonzero(real & (off[:, 0] >= s) & (off[:, 1] <= e) & (e > s))[0] for s, e in spans]


def grounding_postprocess(
    logits: np.ndarray,
    boxes: np.ndarray,
    tokens: list[np.ndarray],
    labels: list[str],
    size: tuple[int, int],
    *,
    box_threshold: float = 0.20,
    text_threshold: float = 0.25,
) -> Detections2D:
    """GroundingDINO's raw outputs -> ``Detections2D`` in pixels, labelled with the given phrases.

    ``logits``: (Q, T) token logits per query; ``boxes``: (Q, 4) normalised
    (cx, cy, w, h); ``tokens[i]``: token indices of ``labels[i]``; ``size``:
    (height, width) of the frame. A query's score for a phrase is the highest
    sigmoid over that phrase's tokens; each query takes its best phrase and
    is kept when that score exceeds ``box_threshold`` and ``text_threshold``
    (the authors' 0.20 / 0.25; unlike the reference code the box score is
    taken over phrase tokens only, so a box matching just the caption's dots
    or [SEP] goes). Sorted by score, best first.
    """
    lg = np.asarray(logits, np.float64)
    if lg.ndim != 2 or np.asarray(boxes).shape != (lg.shape[0], 4):
        raise ValueError(f"grounding_postprocess: logits {lg.shape} and boxes {np.shape(boxes)} do not match")
    if not labels or lg.shape[0] == 0:
        return Detections2D.empty()
    with np.errstate(over="ignore"):
        probs = 1.0 / (1.0 + np.exp(-lg))
    per_phrase = np.stack(
        [probs[:, t].max(axis=1) if len(t) else np.zeros(len(probs)) for t in tokens], axis=1
    )  # (Q, P)
    best = per_phrase.argmax(axis=1)
    score = per_phrase[np.arange(len(best)), best]
    keep = (score > box_threshold) & (score > text_threshold)
    h, w = size
    cx, cy, bw, bh = np.asarray(boxes, np.float64).T
    xyxy = np.stack([(cx - bw / 2) * w, (cy - bh / 2) * h, (cx + bw / 2) * w, (cy + bh / 2) * h], axis=1)
    xyxy = xyxy - 0.5  # continuous image coordinates -> pixel-centre coordinates
    xyxy[:, [0, 2]] = np.clip(xyxy[:, [0, 2]], 0, w - 1)
    xyxy[:, [1, 3]] = np.clip(xyxy[:, [1, 3]], 0, h - 1)
    keep &= (xyxy[:, 2] > xyxy[:, 0]) & (xyxy[:, 3] > xyxy[:, 1])
    idx = np.nonzero(keep)[0]
    idx = idx[np.argsort(-score[idx], kind="stable")]
    return Detections2D(xyxy[idx], score[idx], [labels[best[i]] for i in idx])


class GroundingDinoDetector:
    """``Detector`` backed by GroundingDINO (``IDEA-Research/grounding-dino-tiny`` by default)."""

    def __init__(
        self,
        model: str = "IDEA-Research/grounding-dino-tiny",
        *,
        box_threshold: float = 0.20,
        text_threshold: float = 0.25,
        device: str | None = None,
        model_obj: Any = None,
        processor: Any = None,
    ) -> None:
        """``model``: hub id or local folder. ``model_obj``/``processor``: ready objects (tests, reuse)."""
        if (model_obj is None) != (processor is None):
            raise ValueError("GroundingDinoDetector: pass both model_obj and processor, or neither")
        self.model = str(model)
        self.box_threshold = float(box_threshold)
        self.text_threshold = float(text_threshold)
        self.device = device
        self._net, self._proc = model_obj, processor
        self.name = f"gdino:{self.model}"  # as spelled: the same string means this model everywhere

    def _ready(self) -> tuple[Any, Any]:
        if self._net is None:
            self.device = resolve_device(self.device)
            self._net, self._proc = _load("gdino", self.model, self.device)
        elif self.device is None:
            self.device = str(next(self._net.parameters()).device)
        return self._net, self._proc

    def detect(self, frame: Frame, phrases: list[str]) -> Detections2D:
        """Boxes of ``phrases`` in ``frame``; each label is one of the given phrases."""
        labels = list(dict.fromkeys(p for p in phrases if str(p).strip()))
        if not labels:
            return Detections2D.empty()
        torch = _torch()
        net, proc = self._ready()
        text, spans = grounding_text(labels)
        max_len = int(getattr(net.config, "max_text_len", 256))
        enc = proc.tokenizer(
            [text], return_offsets_mapping=True, return_token_type_ids=True, truncation=True,
            max_length=max_len, return_tensors="pt",
        )
        offsets = enc.pop("offset_mapping")[0].numpy()
        pix = proc.image_processor(images=[frame.rgb], return_tensors="pt")
        inputs = {k: v.to(self.device) for k, v in {**enc, **pix}.items() if k in _GDINO_INPUTS}
        with torch.inference_mode():
            out = net(**inputs)
        return grounding_postprocess(
            out.logits[0].float().cpu().numpy(), out.pred_boxes[0].float().cpu().numpy(),
            phrase_tokens(offsets, spans), labels, frame.shape,
            box_threshold=self.box_threshold, text_threshold=self.text_threshold,
        )


_GDINO_INPUTS = ("input_ids", "attention_mask", "token_type_ids", "pixel_values", "pixel_mask")


# -- SAM ---------------------------------------------------------------------------


class SamSegmenter:
    """``Segmenter`` backed by SAM (``facebook/sam-vit-base`` by default): box + point prompt.

    The image embedding (the expensive part) is kept for the last few images,
    so segmenting several boxes of one frame encodes it once.
    """

    def __init__(
        self,
        model: str = "facebook/sam-vit-base",
        *,
        device: str | None = None,
        model_obj: Any = None,
        processor: Any = None,
        mask_threshold: float = 0.0,
        cache_images: int = 4,
    ) -> None:
        if (model_obj is None) != (processor is None):
            raise ValueError("SamSegmenter: pass both model_obj and processor, or neither")
        self.model = str(model)
        self.device = device
        self.mask_threshold = float(mask_threshold)
        self._net, self._proc = model_obj, processor
        self._cache: OrderedDict[bytes, Any] = OrderedDict()
        self._cache_size = int(cache_images)
        self.name = f"sam:{self.model}"  # as spelled: the same string means this model everywhere

    def _ready(self) -> tuple[Any, Any]:
        if self._net is None:
            self.device = resolve_device(self.device)
            self._net, self._proc = _load("sam", self.model, self.device)
        elif self.device is None:
            self.device = str(next(self._net.parameters()).device)
        return self._net, self._proc

    def _embedding(self, rgb: np.ndarray, pixel_values: Any) -> Any:
        key = hashlib.blake2b(np.ascontiguousarray(rgb).data, digest_size=16).digest() + bytes(str(rgb.shape), "ascii")
        if key in self._cache:
            self._cache.move_to_end(key)
            return self._cache[key]
        emb = self._net.get_image_embeddings(pixel_values.to(self.device))
        self._cache[key] = emb
        while len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return emb

    def segment(self, frame: Frame, box: np.ndarray, point: np.ndarray | None = None) -> np.ndarray:
        """(H, W) bool mask for the (4,) xyxy ``box`` (and (2,) ``point``, default its centre).

        SAM proposes three masks; the one with the highest predicted IoU wins.
        """
        b = np.asarray(box, np.float64).reshape(-1)
        if b.shape != (4,) or not np.all(np.isfinite(b)):
            raise ValueError(f"SamSegmenter.segment: box must be 4 finite numbers, got {box!r}")
        p = (b[:2] + b[2:]) / 2 if point is None else np.asarray(point, np.float64).reshape(2)
        torch = _torch()
        net, proc = self._ready()
        inputs = proc(
            images=frame.rgb, input_boxes=[[b.tolist()]], input_points=[[[p.tolist()]]],
            input_labels=[[[1]]], return_tensors="pt",
        )
        with torch.inference_mode():
            emb = self._embedding(frame.rgb, inputs["pixel_values"])
            out = net(
                image_embeddings=emb,
                input_points=inputs["input_points"].to(self.device, emb.dtype),
                input_labels=inputs["input_labels"].to(self.device),
                input_boxes=inputs["input_boxes"].to(self.device, emb.dtype),
                multimask_output=True,
            )
        masks = proc.image_processor.post_process_masks(
            out.pred_masks.float().cpu(), inputs["original_sizes"], inputs["reshaped_input_sizes"],
            mask_threshold=self.mask_threshold,
        )[0]  # (1, 3, H, W) for the one image
        scores = out.iou_scores[0, 0].float().cpu().numpy()
        mask = np.asarray(masks[0, int(np.argmax(scores))].numpy(), bool)
        if mask.shape != frame.shape:
            raise HFBackendError(f"SamSegmenter: mask shape {mask.shape} != frame {frame.shape}")
        return mask
