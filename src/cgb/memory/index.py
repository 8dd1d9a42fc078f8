"""The memory format: one previous scan's RGB-D frames and poses in a folder.

Layout of one memory folder (``memory/<scan>/``)::

    frame-XXXXXX.color.jpg     RGB, JPEG quality 90
    frame-XXXXXX.depth.png     16-bit depth in millimetres along the optical axis, 0 = no hit
    frame-XXXXXX.instance.png  16-bit objectId per pixel, 0 = unlabelled
    frame-XXXXXX.pose.txt      4x4 camera-to-world in T_s (row-major, metres, OpenCV axes)
    intrinsics.txt             JSON {"width", "height", "fx", "fy", "cx", "cy"} (pixel centres at integers)
    thumbs.color.npy           (N, h, w, 3) uint8: every frame at 1/4 resolution (the middle pixel of each 4x4 block)
    thumbs.depth.npy           (N, h, w) uint16 millimetres, the same pixels of the depth images
    thumbs.instance.npy        (N, h, w) uint16 objectIds, the same pixels of the instance images
    thumbs.json                {"stride", "width", "height", "frame_ids"}: what the thumbnails show
    index.json                 {"format", "scan_id", "mode", "count", "frame_ids", "intrinsics"}; written last

This module holds the names and paths of that layout and reads ``index.json``
(``read_index``); ``cgb.memory.writer`` writes a folder, ``cgb.memory.reader``
reads its frames lazily.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cgb.geometry import Intrinsics

MEMORY_FORMAT = 1
"""Version of the on-disk layout, stored in ``index.json``."""
MODES = ("rendered", "real")
PREVIEW_STRIDE = 4
"""Previews keep every 4th pixel in each direction (1296x968 -> 324x242): the smallest
size at which detector pre-selection keeps its answer on the synthetic benchmark."""
THUMB_FILES = {"rgb": "thumbs.color.npy", "depth": "thumbs.depth.npy", "truth": "thumbs.instance.npy"}
THUMB_INDEX = "thumbs.json"
SUFFIXES = ("color.jpg", "depth.png", "instance.png", "pose.txt")
"""The four files of one frame."""
LAYERS = {"rgb": "color.jpg", "depth": "depth.png", "truth": "instance.png"}


class MemoryStoreError(ValueError):
    """A memory folder or one of its files is missing or corrupt (the message names it)."""


def frame_path(folder: Path, frame_id: int, suffix: str) -> Path:
    """``folder/frame-XXXXXX.<suffix>``."""
    return Path(folder) / f"frame-{int(frame_id):06d}.{suffix}"


def preview_intrinsics(k: Intrinsics, stride: int) -> Intrinsics:
    """The camera of ``subsample(image, stride)``: pixel u' is pixel ``stride * u' + stride // 2``."""
    s, o = int(stride), int(stride) // 2
    return Intrinsics(k.width // s, k.height // s, k.fx / s, k.fy / s, (k.cx - o) / s, (k.cy - o) / s)


def subsample(a: np.ndarray, stride: int) -> np.ndarray:
    """Every ``stride``-th pixel of an (H, W, ...) image, the middle one of each block (no blending)."""
    s = int(stride)
    if s == 1:
        return a
    h, w = a.shape[0] // s, a.shape[1] // s
    return np.ascontiguousarray(a[s // 2::s, s // 2::s][:h, :w])


@dataclass(frozen=True)
class MemoryIndex:
    """What ``index.json`` of a memory folder says."""

    path: Path
    """The memory folder."""
    scan_id: str
    """Scan the frames show."""
    mode: str
    """``rendered`` or ``real``."""
    frame_ids: tuple[int, ...]
    """Frame numbers in trajectory order (file names use them)."""
    intrinsics: Intrinsics
    """Camera of every frame."""

    @property
    def count(self) -> int:
        return len(self.frame_ids)

    def to_json(self) -> dict:
        return {"format": MEMORY_FORMAT, "scan_id": self.scan_id, "mode": self.mode,
                "count": self.count, "frame_ids": list(self.frame_ids), "intrinsics": self.intrinsics.to_dict()}


def read_index(folder: Path) -> MemoryIndex:
    """The index of a complete memory folder (``MemoryStoreError`` if missing or corrupt)."""
    folder = Path(folder)
    path = folder / "index.json"
    if not path.is_file():
        raise MemoryStoreError(f"{path}: missing (memory folder incomplete or not a memory folder)")
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
        ids = tuple(int(i) for i in d["frame_ids"])
        k = Intrinsics.from_dict(d["intrinsics"])
        scan_id, mode = str(d["scan_id"]), str(d["mode"])
    except (ValueError, KeyError, TypeError) as e:
        raise MemoryStoreError(f"{path}: corrupt ({type(e).__name__}: {e})") from e
    if int(d.get("count", len(ids))) != len(ids):
        raise MemoryStoreError(f"{path}: count {d.get('count')} != {len(ids)} frame ids")
    return MemoryIndex(folder, scan_id, mode, ids, k)


def thumbnails_ok(folder: Path, frame_ids: tuple[int, ...] | list[int], k: Intrinsics) -> bool:
    """Whether ``folder``'s thumbnail files exist and describe exactly these frames at this camera."""
    try:
        d = json.loads((Path(folder) / THUMB_INDEX).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    t = preview_intrinsics(k, PREVIEW_STRIDE)
    return (d.get("stride") == PREVIEW_STRIDE and d.get("frame_ids") == [int(f) for f in frame_ids]
            and d.get("width") == t.width and d.get("height") == t.height
            and all((Path(folder) / f).is_file() for f in THUMB_FILES.values()))
