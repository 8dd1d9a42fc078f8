"""What one frame shows the oracle, and at what size a VLM is shown it.

For every frame, the instances visible in its instance image (read through
``require_truth``) with what a viewer of the image could tell about each:

- ``pixels``, mask box and centroid in the image, mean depth (metres);
- *truncation*: the share of its outline on the image border;
- *occlusion*: the share of its outline next to a nearer surface (a
  neighbouring pixel whose depth is more than ``OCCLUSION_DEPTH_M`` smaller):
  something stands in front of it there;
- ``visible_fraction`` = 1 - truncation - occlusion (clipped to [0, 1]), an
  estimate of how much of the object the image shows;
- brightness (mean luminance of its pixels, 0..1) and edge contrast (mean
  luminance step across its own outline), from the RGB image;
- *contact*: for each pair of instances, how many outline pixels of one touch
  the other at a similar depth (within ``CONTACT_DEPTH_M``): they touch in the
  image and in depth;
- its *visible surface*: the mask back-projected with the frame's depth and
  pose (large masks on a pixel grid of about ``POINT_BUDGET`` points).

Nothing is pooled across frames here: a frame's evidence is that frame's.

``shown_scale`` says how large a frame is when a VLM sees it: the stitched
grid the chat backend would build for that many views (``cgb.perception.
stitching.plan_layout``, longer side at most 2048 px), then the image detail
(``high``: the API fits the image into 2048 x 2048 and its shorter side into
768 px; ``low``: into 512 x 512). An instance is *recognisable* in a shown
image when its mask covers at least ``MIN_SEEN_PX`` pixels at that scale.
"""

from __future__ import annotations

import math
import threading
import weakref
from dataclasses import dataclass, field

import numpy as np

from cgb.frame import Frame
from cgb.lazyframe import content_key
from cgb.once import OnceLRU
from cgb.perception.stitching import plan_layout
from cgb.truth import require_truth

MIN_PIXELS = 16
"""Instances with fewer mask pixels are not evidence at all."""
MIN_PIXEL_FRACTION = 0.0005
"""The detector finds instances covering at least this share of the image's pixels (0.05%)."""
MIN_SEEN_PX = 48.0
"""A VLM recognises an object from this many mask pixels in the image as shown."""
OCCLUSION_DEPTH_M = 0.05
"""A neighbour this much nearer than the object's pixel hides the object there."""
CONTACT_DEPTH_M = 0.08
"""Two touching masks are in contact when their depths there differ by at most this."""
POINT_BUDGET = 40_000
"""Approximate number of back-projected points kept per frame."""
STITCH_MAX_IMAGES = 6
"""Images per VLM call the chat backend stitches views into (``PromptConfig.max_images``)."""
STITCH_LONG_SIDE = 2048
"""Longer side of a stitched image (``PromptConfig.long_side``)."""
_DETAIL_FIT = {"high": (2048, 768), "low": (512, 0)}


@dataclass(frozen=True)
class Seen:
    """One instance as one frame shows it."""

    obj_id: int
    pixels: int
    """Mask pixel count, at the frame's own resolution."""
    bbox: tuple[int, int, int, int]
    """Mask box (u0, v0, u1, v1), inclusive pixel centres."""
    centre: tuple[float, float]
    """Mask centroid (u, v), pixels."""
    depth: float
    """Mean depth of the mask, metres (0 without depth)."""
    truncation: float
    """Share of the mask's outline on the image border."""
    occlusion: float
    """Share of the mask's outline next to a nearer surface."""
    brightness: float
    """Mean luminance of the mask's pixels, 0..1."""
    contrast: float
    """Mean luminance step across the mask's own outline, 0..1."""
    surface: _Surface = field(repr=False, compare=False)
    """The frame's back-projected surfaces, computed when first read (``points``)."""

    @property
    def points(self) -> np.ndarray:
        """(N, 3) float32 world points of the visible surface, metres (may be empty)."""
        return self.surface.of(self.obj_id)

    @property
    def cut(self) -> bool:
        """The image border cuts the object."""
        return self.truncation > 0

    @property
    def visible_fraction(self) -> float:
        """Estimated share of the object that the image shows, 0..1."""
        return float(np.clip(1.0 - self.truncation - self.occlusion, 0.0, 1.0))

    def size_px(self, scale: float = 1.0) -> float:
        """Square root of the mask area in the image shown at ``scale``, pixels."""
        return math.sqrt(self.pixels) * scale

    def recognisable(self, scale: float = 1.0) -> bool:
        """A VLM shown the image at ``scale`` recognises it."""
        return self.pixels * scale * scale >= MIN_SEEN_PX


@dataclass(frozen=True)
class FrameEvidence:
    """What one frame shows, per instance id (instances of at least ``MIN_PIXELS`` pixels)."""

    scan_id: str
    shape: tuple[int, int]
    """(height, width) of the frame."""
    seen: dict[int, Seen]
    contact: dict[tuple[int, int], int]
    """(a, b) -> outline pixels of ``a`` touching ``b`` at a similar depth."""

    def detectable(self, obj_id: int) -> bool:
        """The detector finds it: at least ``MIN_PIXEL_FRACTION`` of the image."""
        seen = self.seen.get(obj_id)
        return seen is not None and seen.pixels >= MIN_PIXEL_FRACTION * self.shape[0] * self.shape[1]

    def touches(self, a: int, b: int) -> bool:
        return self.contact.get((a, b), 0) + self.contact.get((b, a), 0) > 0


def shown_scale(shape: tuple[int, int], n_views: int = 1, detail: str = "high") -> float:
    """Factor from a frame's pixels to the pixels of the image the VLM receives.

    ``n_views`` frames of ``shape`` (height, width) stitched as the chat
    backend does, then fitted by the API's ``detail`` rule. Never above 1.
    """
    h, w = shape
    _, rows, cols = plan_layout(max(1, n_views), max_images=STITCH_MAX_IMAGES, aspect=w / h)[0]
    sw, sh = cols * w, rows * h
    s = min(1.0, STITCH_LONG_SIDE / max(sw, sh))
    fit, short = _DETAIL_FIT.get(detail, _DETAIL_FIT["high"])
    s *= min(1.0, fit / max(sw * s, sh * s))
    if short:
        s *= min(1.0, short / min(sw * s, sh * s))
    return s


_CACHE: weakref.WeakKeyDictionary[Frame, FrameEvidence] = weakref.WeakKeyDictionary()
SHARED_FRAMES = 8192
"""Evidence kept per stored image (``content_key``), least recently used out first: 27
memories of 300 frames; an entry is the per-instance numbers only (a few KB), its surfaces
are not kept."""
_SHARED = OnceLRU(SHARED_FRAMES)


def _ids_of(counts: np.ndarray) -> list[int]:
    """Instance ids with at least ``MIN_PIXELS`` pixels (0, no instance, excluded)."""
    return [int(i) for i in np.nonzero(counts >= MIN_PIXELS)[0] if i != 0]


def _sampled(truth: np.ndarray, counts: np.ndarray, ids: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of the pixels sampled for per-object means and surfaces: big masks on a
    pixel grid of about ``POINT_BUDGET`` points, small ones at full resolution."""
    h, w = truth.shape
    stride = max(1, int(np.ceil(np.sqrt(h * w / POINT_BUDGET))))
    keep = np.zeros(len(counts), bool)
    keep[ids] = True
    full = keep & (counts < 400 * stride * stride)
    samp = full[truth]
    samp[::stride, ::stride] |= keep[truth[::stride, ::stride]]
    return np.nonzero(samp)


def _truth(frame: Frame) -> np.ndarray:
    truth = np.asarray(require_truth(frame))
    if truth.size and truth.min() < 0:
        raise ValueError(f"oracle perception: frame {frame.frame_id}: negative ids in its instance image")
    return np.ascontiguousarray(truth if truth.dtype.kind in "iu" else truth.astype(np.int64))


class _Surface:
    """A frame's sampled mask pixels, back-projected to world points on first use.

    The detector reads every memory frame's evidence but never its surfaces, so
    nothing is kept for them until the first ``points``: then the frame's images
    are read again (``_sampled``, the pixels the evidence's means used) and
    back-projected as ``Intrinsics.backproject(depth, pose, mask)`` does. It holds
    the frame weakly: evidence is cached per frame and must not keep it alive.
    """

    def __init__(self, frame: Frame) -> None:
        self._frame = weakref.ref(frame)
        self._pts: np.ndarray | None = None
        self._order = self._sorted = None
        self._lock = threading.Lock()

    def _build(self) -> None:
        frame = self._frame()
        if frame is None:
            raise RuntimeError("oracle evidence: surfaces read after their frame was dropped")
        truth = _truth(frame)
        depth = np.asarray(frame.depth, np.float32)
        if depth.shape != frame.intrinsics.shape:
            raise ValueError(f"backproject: depth shape {depth.shape} != intrinsics {frame.intrinsics.shape}")
        counts = np.bincount(truth.ravel())
        vs, us = _sampled(truth, counts, _ids_of(counts))
        z = depth[vs, us]
        valid = z > 0
        ids = truth[vs[valid], us[valid]]
        self._pts = frame.intrinsics.backproject_pixels(us[valid], vs[valid], z[valid], frame.pose)
        self._order = np.argsort(ids, kind="stable")
        self._sorted = ids[self._order]

    def of(self, obj_id: int) -> np.ndarray:
        with self._lock:
            if self._pts is None:
                self._build()
        lo, hi = np.searchsorted(self._sorted, [obj_id, obj_id + 1])
        return self._pts[self._order[lo:hi]]


_LUMA = np.array([0.299, 0.587, 0.114], np.float32) / 255.0


def _luminance(rgb: np.ndarray) -> np.ndarray:
    """(..., 3) uint8 RGB -> (...) float32 luminance in 0..1."""
    return rgb.astype(np.float32) @ _LUMA


def _neighbours(flat: np.ndarray, w: int, axis: int) -> np.ndarray:
    """Flat indices ``a`` of the pixels whose next pixel along ``axis`` (``a + w`` below, ``a + 1``
    to the right) has another id, in row-major order."""
    if axis == 0:
        return np.flatnonzero(flat[:-w] != flat[w:])
    d = flat[:-1] != flat[1:]
    d[w - 1::w] = False  # a row's last pixel and the next row's first are not neighbours
    return np.flatnonzero(d)


def _outline(truth: np.ndarray, depth: np.ndarray, rgb: np.ndarray, n: int) -> tuple[np.ndarray, ...]:
    """Per id: outline edges (total, border, occluded), luminance steps, and contact pairs;
    and the flat indices of the horizontal id changes (``_boxes`` reads its runs from them)."""
    w = truth.shape[1]
    flat, dflat, cflat = truth.ravel(), depth.ravel(), rgb.reshape(-1, 3)
    total = np.zeros(n, np.int64)
    border = np.zeros(n, np.int64)
    occl = np.zeros(n, np.int64)
    step = np.zeros(n, np.float64)
    own = np.zeros(n, np.int64)
    pairs: list[np.ndarray] = []
    for edge in (truth[0], truth[-1], truth[:, 0], truth[:, -1]):
        border += np.bincount(edge, minlength=n)
    total += border
    changes = np.zeros(0, np.int64)
    for axis in (0, 1):
        # Only the pixels on an outline are gathered (a few percent of the image).
        a = _neighbours(flat, w, axis)
        if axis == 1:
            changes = a
        if not len(a):
            continue
        b = a + (w if axis == 0 else 1)
        ia, ib = flat[a], flat[b]
        da, db = dflat[a], dflat[b]
        la, lb = _luminance(cflat[a]), _luminance(cflat[b])
        for me, other, dm, do, lm, lo in ((ia, ib, da, db, la, lb), (ib, ia, db, da, lb, la)):
            total += np.bincount(me, minlength=n)
            hidden = (do > 0) & (dm > 0) & (do < dm - OCCLUSION_DEPTH_M)
            occl += np.bincount(me[hidden], minlength=n)
            mine = ~hidden
            own += np.bincount(me[mine], minlength=n)
            step += np.bincount(me[mine], weights=np.abs(lm - lo)[mine], minlength=n)
            touch = (dm > 0) & (do > 0) & (np.abs(dm - do) <= CONTACT_DEPTH_M)
            pairs.append(me[touch].astype(np.int64) * n + other[touch])
    contrast = np.divide(step, own, out=np.zeros(n), where=own > 0)
    codes = np.concatenate(pairs) if pairs else np.zeros(0, np.int64)
    return total, border, occl, contrast, codes, changes


def _boxes(flat: np.ndarray, w: int, changes: np.ndarray, ids: list[int]) -> dict[int, tuple[int, int, int, int]]:
    """Mask box (u0, v0, u1, v1), inclusive, of each of ``ids``, from the image's horizontal runs
    (a run starts at each row and after each change of id along it, ``changes``)."""
    size = flat.size
    starts = np.sort(np.concatenate([np.arange(0, size, w), changes + 1]))
    ends = np.append(starts[1:], size) - 1
    rid = flat[starts]
    order = np.argsort(rid, kind="stable")  # runs by id, in row-major order within an id
    rid, starts, ends = rid[order], starts[order], ends[order]
    rows = starts // w
    group, first = np.unique(rid, return_index=True)
    last = np.append(first[1:], len(rid)) - 1
    umin = np.minimum.reduceat(starts - rows * w, first)
    umax = np.maximum.reduceat(ends - rows * w, first)
    at = np.searchsorted(group, ids)
    return {i: (int(umin[g]), int(rows[first[g]]), int(umax[g]), int(rows[last[g]]))
            for i, g in zip(ids, at.tolist(), strict=True)}


def frame_evidence(frame: Frame) -> FrameEvidence:
    """Evidence of one frame (computed once per frame object, and once per stored image).

    Frames showing the same stored images (``cgb.lazyframe.content_key``: one memory
    frame handed to many episodes) share the per-instance numbers; each gets its own
    surfaces, from its own pose.
    """
    cached = _CACHE.get(frame)
    if cached is not None:
        return cached
    key = content_key(frame)
    if key is None:
        ev = _compute(frame)
    else:  # episodes asking for one image at once wait for the first to compute it
        # Every frame gets its own surfaces, also the one that computed the numbers: the
        # table must not keep points that outlive their frame (0.5 MB per memory frame).
        ev = _rebound(_SHARED.get_or(key, lambda: _compute(frame)), frame)
    _CACHE[frame] = ev
    return ev


def _rebound(ev: FrameEvidence, frame: Frame) -> FrameEvidence:
    """``ev`` with the surfaces of ``frame`` (same pixels, maybe another pose)."""
    surface = _Surface(frame)
    seen = {i: _with_surface(s, surface) for i, s in ev.seen.items()}
    return FrameEvidence(scan_id=frame.scan_id, shape=ev.shape, seen=seen, contact=ev.contact)


def _with_surface(s: Seen, surface: _Surface) -> Seen:
    """``replace(s, surface=surface)`` without the dataclass machinery: every episode rebinds
    the instances of every memory frame it reads (~3000 a sample), and ``replace`` took 15 us each."""
    out = object.__new__(Seen)
    out.__dict__.update(s.__dict__)
    out.__dict__["surface"] = surface
    return out


def _compute(frame: Frame) -> FrameEvidence:
    truth = _truth(frame)
    h, w = truth.shape
    depth = np.asarray(frame.depth, np.float32)
    rgb = np.asarray(frame.rgb)
    n = int(truth.max(initial=0)) + 1
    counts = np.bincount(truth.ravel(), minlength=n)
    ids = _ids_of(counts)
    total, border, occl, contrast, codes, changes = _outline(truth, depth, rgb, n)
    boxes = _boxes(truth.ravel(), w, changes, ids)
    vs, us = _sampled(truth, counts, ids)
    sid = truth[vs, us]
    ns = np.bincount(sid, minlength=n)
    su = np.bincount(sid, weights=us, minlength=n)
    sv = np.bincount(sid, weights=vs, minlength=n)
    sl = np.bincount(sid, weights=_luminance(rgb[vs, us]), minlength=n)
    dz = depth[vs, us]
    valid = dz > 0
    sd = np.bincount(sid[valid], weights=dz[valid], minlength=n)
    nd = np.bincount(sid[valid], minlength=n)
    if depth.shape != frame.intrinsics.shape:
        raise ValueError(f"backproject: depth shape {depth.shape} != intrinsics {frame.intrinsics.shape}")
    surface = _Surface(frame)
    seen: dict[int, Seen] = {}
    for i in ids:
        t = max(1, int(total[i]))
        m = max(1, int(ns[i]))
        seen[i] = Seen(
            obj_id=i, pixels=int(counts[i]), bbox=boxes[i],
            centre=(float(su[i] / m), float(sv[i] / m)),
            depth=float(sd[i] / nd[i]) if nd[i] else 0.0,
            truncation=float(border[i] / t), occlusion=float(occl[i] / t),
            brightness=float(sl[i] / m), contrast=float(contrast[i]), surface=surface,
        )
    contact: dict[tuple[int, int], int] = {}
    if len(codes):
        uniq, cnt = np.unique(codes, return_counts=True)
        for code, c in zip(uniq.tolist(), cnt.tolist(), strict=True):
            a, b = divmod(code, n)
            if a in seen and b in seen:
                contact[(a, b)] = c
    return FrameEvidence(scan_id=frame.scan_id, shape=(h, w), seen=seen, contact=contact)
