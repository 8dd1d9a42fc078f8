"""2D -> 3D: from a 2D mask in an RGB-D frame to a cleaned point cloud and a box.

These are VLM-Grounder's projection steps, shared by the baselines and MCG:
refine the segmenter's mask (erode, keep the largest components), denoise the
depth, back-project the masked pixels, random-downsample, remove statistical
outliers, take the axis-aligned box. Plus the multi-view pieces: choosing
which other frames see the same object (``select_ensemble_frames``), fusing
their masks (``fuse_ensemble``) and MCG's volume filter.

Everything here is a pure function of frames (rgb, depth, pose, intrinsics)
and perception outputs; nothing reads the instance-id layer of frames.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from cgb.frame import Frame
from cgb.geometry import Box3D, random_downsample, statistical_outlier_mask
from cgb.methods.depth import denoise_depth
from cgb.perception.base import Detector, Segmenter

__all__ = [
    "EnsembleResult",
    "box_of",
    "clean_cloud",
    "denoise_depth",
    "erode_px_for",
    "fuse_ensemble",
    "mask_to_points",
    "match_mask",
    "refine_mask",
    "select_ensemble_frames",
    "visible_share",
    "volume_filter",
]

_EIGHT = np.ones((3, 3), bool)


def refine_mask(mask: np.ndarray, *, erode_px: int = 15, keep_components: int = 2) -> np.ndarray:
    """Erode a segmentation mask and keep its largest connected components.

    ``mask``: (H, W) bool. Erosion uses an ``erode_px`` x ``erode_px`` square
    kernel (VLM-Grounder: 15 px at 1296x968; scale it for smaller images);
    the image border does not erode (as OpenCV's default), so masks of
    objects cut by the border keep their border pixels. When erosion would
    empty the mask the kernel is halved until something survives (a small
    object stays a small mask rather than vanishing). Of the 8-connected
    components the ``keep_components`` largest are kept. Returns (H, W) bool.
    """
    m = np.asarray(mask, dtype=bool)
    if m.ndim != 2:
        raise ValueError(f"refine_mask: expected an (H, W) mask, got shape {m.shape}")
    if not m.any():
        return m.copy()
    rows, cols = np.nonzero(m.any(axis=1))[0], np.nonzero(m.any(axis=0))[0]
    pad = max(1, int(erode_px))
    r0, r1 = max(0, rows[0] - pad), min(m.shape[0], rows[-1] + pad + 1)
    c0, c1 = max(0, cols[0] - pad), min(m.shape[1], cols[-1] + pad + 1)
    crop = m[r0:r1, c0:c1]
    # Outside the crop is background, except where the crop meets the image border.
    k = int(erode_px)
    eroded = crop
    while k > 1:
        cand = _erode(crop, k, (r0 == 0, r1 == m.shape[0], c0 == 0, c1 == m.shape[1]))
        if cand.any():
            eroded = cand
            break
        k //= 2
    labels, n = ndimage.label(eroded, structure=_EIGHT)
    if n > keep_components:
        sizes = np.bincount(labels.ravel())[1:]
        keep = np.argsort(-sizes, kind="stable")[:keep_components] + 1
        eroded = np.isin(labels, keep)
    out = np.zeros_like(m)
    out[r0:r1, c0:c1] = eroded
    return out


def _erode(crop: np.ndarray, k: int, at_border: tuple[bool, bool, bool, bool]) -> np.ndarray:
    """Binary erosion by a k x k square; crop edges that are image borders count as inside."""
    top, bottom, left, right = at_border
    p = k // 2 + 1
    padded = np.pad(crop, p, mode="constant", constant_values=False)
    # Replicate the mask across image borders so they do not erode it.
    if top:
        padded[:p] = padded[p]
    if bottom:
        padded[-p:] = padded[-p - 1]
    if left:
        padded[:, :p] = padded[:, p : p + 1]
    if right:
        padded[:, -p:] = padded[:, -p - 1 : -p]
    er = ndimage.minimum_filter(padded.view(np.uint8), size=k, mode="nearest").astype(bool)
    return er[p:-p, p:-p]


def mask_to_points(
    frame: Frame,
    mask: np.ndarray,
    *,
    denoise: bool = True,
    min_depth: float = 0.25,
    max_jump: float = 0.010,
    max_bend: float | None = 0.002,
) -> np.ndarray:
    """Back-project the masked pixels of ``frame`` to (N, 3) float32 world points (metres).

    With ``denoise`` the depth is cleaned by ``denoise_depth`` first (only the
    mask's bounding rows/columns plus the neighbours the rule needs, so the
    cost follows the mask, not the image). Pixels without depth are skipped.
    """
    m = np.asarray(mask, dtype=bool)
    if m.shape != frame.shape:
        raise ValueError(f"mask_to_points: mask shape {m.shape} != frame {frame.shape}")
    if not m.any():
        return np.zeros((0, 3), np.float32)
    rows, cols = np.nonzero(m.any(axis=1))[0], np.nonzero(m.any(axis=0))[0]
    r0, r1 = rows[0], rows[-1] + 1
    # Two spare columns per side hold the 5-pixel window of the rule, so the crop's
    # result equals the full image's on every masked pixel.
    c0, c1 = max(0, cols[0] - 2), min(m.shape[1], cols[-1] + 3)
    depth = frame.depth[r0:r1, c0:c1]
    if denoise:
        depth = denoise_depth(depth, min_depth=min_depth, max_jump=max_jump, max_bend=max_bend)
    sel = m[r0:r1, c0:c1] & (depth > 0)
    vs, us = np.nonzero(sel)
    z = depth[vs, us].astype(np.float32)
    k = frame.intrinsics
    x = ((us + c0).astype(np.float32) - np.float32(k.cx)) / np.float32(k.fx) * z
    y = ((vs + r0).astype(np.float32) - np.float32(k.cy)) / np.float32(k.fy) * z
    # Column by column: faster than an (N, 3) @ (3, 3) matmul for large N.
    r = frame.pose.rotation.astype(np.float32)
    t = frame.pose.position.astype(np.float32)
    out = np.empty((len(z), 3), np.float32)
    for i in range(3):
        out[:, i] = r[i, 0] * x + r[i, 1] * y + r[i, 2] * z + t[i]
    return out


def clean_cloud(
    points: np.ndarray, *, downsample: float | None = 0.1, k: int = 5, std: float = 1.0, seed: int = 0
) -> np.ndarray:
    """Random-downsample to a ``downsample`` share (None = keep all), then drop statistical outliers.

    The outlier rule is Open3D's ``remove_statistical_outlier(k, std)``: a point
    goes when its mean distance to its ``k`` nearest neighbours exceeds the
    cloud's mean of that by more than ``std`` standard deviations. Seeded;
    returns (M, 3) float32.
    """
    p = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    if len(p) == 0:
        return p.copy()
    if downsample is not None and downsample < 1.0:
        p = random_downsample(p, downsample, seed)
    return p[statistical_outlier_mask(p, k, std)].astype(np.float32)


def box_of(points: np.ndarray, *, min_points: int = 1) -> Box3D | None:
    """Axis-aligned box of (N, 3) points, or None with fewer than ``min_points`` finite points."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) < max(1, min_points):
        return None
    return Box3D.from_points(p)


def volume_filter(clouds: list[np.ndarray], ratio: float = 2.2) -> list[np.ndarray]:
    """MCG's multi-view filter: drop oversized clouds (merged with a neighbour or background).

    Clouds are sorted by the volume of their axis-aligned box, largest first;
    while the largest is at least ``ratio`` times the next one it is dropped.
    Empty clouds are dropped. Returns the survivors, largest first.
    """
    kept = [np.asarray(c, np.float32).reshape(-1, 3) for c in clouds]
    kept = [c for c in kept if len(c)]
    vols = [Box3D.from_points(c).volume for c in kept]
    order = sorted(range(len(kept)), key=lambda i: -vols[i])
    while len(order) > 1 and vols[order[0]] >= ratio * vols[order[1]]:
        order.pop(0)
    return [kept[i] for i in order]


# -- multi-view ensemble ---------------------------------------------------


def visible_share(
    points: np.ndarray, frame: Frame, *, depth_tol: float = 0.05, max_points: int = 4000
) -> float:
    """Share of ``points`` (N, 3) that ``frame`` sees: inside the image, in front, not occluded.

    A point counts as seen when it projects inside the image and the frame's
    depth at that pixel is within ``depth_tol`` metres of the point's own
    depth (a nearer surface there means it is occluded; no depth means the
    frame shows nothing there). Up to ``max_points`` evenly strided points are
    tested. Returns a share in [0, 1] (0 for no points).
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(p) == 0:
        return 0.0
    if len(p) > max_points:
        p = p[:: int(np.ceil(len(p) / max_points))]
    return float(_seen(p, frame, depth_tol).mean())


def _seen(points: np.ndarray, frame: Frame, depth_tol: float) -> np.ndarray:
    """(N,) bool per point: projects into ``frame`` and agrees with its depth."""
    k = frame.intrinsics
    uv, z = k.project(points, frame.pose)
    ok = k.in_image(uv, z)
    seen = np.zeros(len(points), bool)
    if not ok.any():
        return seen
    px = np.rint(uv[ok]).astype(np.int64)
    d = frame.depth[px[:, 1], px[:, 0]]
    seen[ok] = (d > 0) & (np.abs(d - z[ok]) <= depth_tol)
    return seen


def select_ensemble_frames(
    ref_points: np.ndarray,
    frames: list[Frame],
    *,
    max_frames: int = 7,
    depth_tol: float = 0.05,
    min_visible: float = 0.3,
) -> list[int]:
    """Indices of the ``frames`` that see the object of ``ref_points``, best first.

    Our replacement for VLM-Grounder's PATS feature matcher, which finds the
    other views showing the same object: instead of matching pixels we use the
    depth and poses we already have. The reference cloud (N, 3), world metres,
    is projected into each candidate frame; a point is *visible* there when it
    lands inside the image and the frame's depth at that pixel agrees with
    the point's depth within ``depth_tol`` metres (so points hidden behind a
    nearer surface, or where the object has moved away, do not count). Frames
    where the visible share of the cloud is at least ``min_visible`` are kept,
    sorted by that share (ties: earlier frame first), at most ``max_frames``.
    """
    p = np.asarray(ref_points, dtype=np.float64).reshape(-1, 3)
    if len(p) == 0 or max_frames <= 0:
        return []
    shares = [visible_share(p, f, depth_tol=depth_tol) for f in frames]
    order = sorted(range(len(frames)), key=lambda i: (-shares[i], i))
    return [i for i in order if shares[i] >= min_visible][:max_frames]


def erode_px_for(frame: Frame, base: int = 15) -> int:
    """VLM-Grounder's 15 px erosion kernel at 1296 px width, scaled to ``frame``'s width."""
    return max(1, int(round(base * frame.shape[1] / 1296)))


@dataclass
class EnsembleResult:
    """Outcome of ``fuse_ensemble``."""

    box: Box3D | None
    """Box of the fused, cleaned cloud; None when there were no points."""
    points: np.ndarray
    """(N, 3) float32 fused cloud after cleaning, world metres."""
    picked: list[int] = field(default_factory=list)
    """Indices of the frames that see the reference cloud (``select_ensemble_frames``)."""
    used: list[int] = field(default_factory=list)
    """Of those, the frames where a detection's mask matched and gave points."""
    overlaps: list[float] = field(default_factory=list)
    """Per used frame: share of the visible reference points inside the chosen mask."""


def match_mask(
    frame: Frame,
    ref_points: np.ndarray,
    detector: Detector,
    segmenter: Segmenter,
    phrase: str,
    *,
    depth_tol: float = 0.05,
    min_score: float = 0.25,
    max_box_share: float = 0.75,
    min_overlap: float = 0.3,
) -> tuple[np.ndarray, float] | None:
    """The mask in ``frame`` of the detection of ``phrase`` that covers the reference cloud best.

    Detections below ``min_score`` or covering more than ``max_box_share`` of
    the image are ignored. The visible reference points (see
    ``visible_share``) are projected into the frame; boxes holding fewer than
    ``min_overlap`` of them are not segmented; of the rest, the mask (box +
    centre-point prompt) holding the largest share wins if that share is at
    least ``min_overlap``. Returns (mask (H, W) bool, share) or None.
    """
    p = np.asarray(ref_points, dtype=np.float64).reshape(-1, 3)
    if len(p) > 4000:
        p = p[:: int(np.ceil(len(p) / 4000))]
    seen = _seen(p, frame, depth_tol)
    if not seen.any():
        return None
    uv, _ = frame.intrinsics.project(p[seen], frame.pose)
    px = np.rint(uv).astype(np.int64)
    dets = detector.detect(frame, [phrase])
    h, w = frame.shape
    keep = (dets.scores >= min_score) & (dets.area <= max_box_share * w * h)
    best: tuple[np.ndarray, float] | None = None
    for box in dets.xyxy[keep]:
        inside = (px[:, 0] >= box[0]) & (px[:, 0] <= box[2]) & (px[:, 1] >= box[1]) & (px[:, 1] <= box[3])
        if inside.mean() < min_overlap:
            continue
        centre = np.array([(box[0] + box[2]) / 2, (box[1] + box[3]) / 2], np.float32)
        mask = np.asarray(segmenter.segment(frame, box, centre), bool)
        share = float(mask[px[:, 1], px[:, 0]].mean())
        if share >= min_overlap and (best is None or share > best[1]):
            best = (mask, share)
    return best


def fuse_ensemble(
    ref_points: np.ndarray,
    frames: list[Frame],
    detector: Detector,
    segmenter: Segmenter,
    phrase: str,
    *,
    max_frames: int = 7,
    depth_tol: float = 0.05,
    min_visible: float = 0.3,
    min_score: float = 0.25,
    max_box_share: float = 0.75,
    min_overlap: float = 0.3,
    include_reference: bool = True,
    seed: int = 0,
) -> EnsembleResult:
    """VLM-Grounder's multi-frame ensemble on our frame matcher.

    Picks the ``frames`` that see ``ref_points`` (``select_ensemble_frames``),
    finds the object's mask in each (``match_mask``: detector boxes for
    ``phrase`` + segmenter, the mask overlapping the reference cloud's
    projection most), refines it (``refine_mask`` with the scaled 15 px
    kernel), back-projects it with denoised depth, unites the clouds (with the
    reference cloud when ``include_reference``), cleans the union
    (``clean_cloud``) and boxes it. ``detector``/``segmenter`` follow the
    ``cgb.perception.base`` protocols.
    """
    ref = np.asarray(ref_points, dtype=np.float32).reshape(-1, 3)
    picked = select_ensemble_frames(
        ref, frames, max_frames=max_frames, depth_tol=depth_tol, min_visible=min_visible
    )
    clouds = [ref] if include_reference and len(ref) else []
    used: list[int] = []
    overlaps: list[float] = []
    for i in picked:
        frame = frames[i]
        found = match_mask(
            frame, ref, detector, segmenter, phrase, depth_tol=depth_tol,
            min_score=min_score, max_box_share=max_box_share, min_overlap=min_overlap,
        )
        if found is None:
            continue
        pts = mask_to_points(frame, refine_mask(found[0], erode_px=erode_px_for(frame)))
        if len(pts):
            clouds.append(pts)
            used.append(i)
            overlaps.append(found[1])
    fused = clean_cloud(np.concatenate(clouds), seed=seed) if clouds else np.zeros((0, 3), np.float32)
    return EnsembleResult(box_of(fused), fused, picked, used, overlaps)
