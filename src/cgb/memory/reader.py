"""``MemoryStore``: a lazy reader of one memory folder (layout in ``cgb.memory.index``).

Nothing but ``index.json`` and ``intrinsics.txt`` is read up front. Poses are
read once, on first use; colour, depth and the instance image are separate
layers, each decoded only when a frame's ``rgb``, ``depth`` or ``truth`` is
looked at. ``store[i]`` is a ``MemoryFrame``: a ``Frame`` whose images are
read on first access (so a method can hold all 300 frames of a memory for the
price of their poses), and ``preview(i)`` the frame at 1/``PREVIEW_STRIDE``
resolution for quick looks over many frames (detector pre-selection, free
space, ...), served from the folder's thumbnail files (``thumbs.*.npy``,
written by ``write_memory``) or, for folders without them, computed once from
the full frame.

Decoded images sit in one process-wide LRU bounded in bytes
(``CGB_MEMORY_CACHE_MB``, default 256), shared by every store and thread;
arrays handed out are read-only so that no caller can change what the next one
sees (copy to edit). A ``MemoryFrame`` is a ``cgb.lazyframe.LazyFrame``: what it
reads from is not in its attributes.
"""

from __future__ import annotations

import json
import logging
import threading
import weakref
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from cgb import limits
from cgb.frame import Frame
from cgb.geometry import Intrinsics, Pose, PoseError
from cgb.lazyframe import ByteLRU, LazyFrame, budget_from_env, source_of
from cgb.memory.index import (
    LAYERS,
    PREVIEW_STRIDE,
    THUMB_FILES,
    MemoryStoreError,
    frame_path,
    preview_intrinsics,
    read_index,
    subsample,
    thumbnails_ok,
)

log = logging.getLogger(__name__)

PIXELS = ByteLRU(budget_from_env("CGB_MEMORY_CACHE_MB", 256))
"""The process's cache of decoded memory images."""


@dataclass(frozen=True)
class _Source:
    store: MemoryStore
    index: int
    level: int
    """1: full frame; ``PREVIEW_STRIDE``: its preview."""

    @property
    def key(self) -> tuple[str, int, int]:
        """What these pixels are: the store's files (``MemoryStore._key``), frame and level."""
        return self.store._key, self.index, self.level

    def layer(self, name: str) -> np.ndarray:
        return self.store.layer(name, self.index, self.level)


class MemoryFrame(LazyFrame):
    """A memory frame whose colour, depth and instance image are read on first access."""

    def preview(self, stride: int = PREVIEW_STRIDE) -> Frame:
        """The frame at 1/``stride`` resolution (``subsample``); lazy and from thumbnails at ``PREVIEW_STRIDE``."""
        s = source_of(self)
        if s.level != 1:
            raise ValueError("MemoryFrame.preview: already a preview")
        if stride == PREVIEW_STRIDE:
            return self._copy(_Source(s.store, s.index, stride), intrinsics=preview_intrinsics(self.intrinsics, stride))
        truth = self.truth
        return Frame(subsample(self.rgb, stride), subsample(self.depth, stride), self.pose,
                     preview_intrinsics(self.intrinsics, stride), None if truth is None else subsample(truth, stride),
                     self.frame_id, self.scan_id)

    def __repr__(self) -> str:
        s = source_of(self)
        level = "" if s is None or s.level == 1 else f", preview 1/{s.level}"
        return f"MemoryFrame(scan={self.scan_id!r}, frame_id={self.frame_id}{level})"


class MemoryStore:
    """Lazy reader of a memory folder: ``store[i]`` is the i-th frame (a ``MemoryFrame``).

    ``reads`` counts the image files decoded per layer (``rgb``, ``depth``, ``truth``), the
    thumbnail files opened (``thumbs:<layer>``) and the frame thumbnails read (``thumb:<layer>``).
    """

    def __init__(self, folder: Path, *, cache: ByteLRU | None = None) -> None:
        self.folder = Path(folder)
        self.index = read_index(self.folder)
        self.cache = cache if cache is not None else PIXELS
        self.reads: Counter[str] = Counter()
        self._poses: list[Pose] | None = None
        self._frames: weakref.WeakValueDictionary[int, MemoryFrame] = weakref.WeakValueDictionary()
        self._lock = threading.Lock()
        self._thumbs: bool | None = None
        self._layouts: dict[str, tuple[Path, int, tuple[int, ...], np.dtype]] = {}
        kp = self.folder / "intrinsics.txt"
        try:
            self.intrinsics = Intrinsics.from_dict(json.loads(kp.read_text(encoding="utf-8")))
        except FileNotFoundError:
            raise MemoryStoreError(f"{kp}: missing file") from None
        except (ValueError, KeyError, TypeError) as e:
            raise MemoryStoreError(f"{kp}: corrupt ({e})") from e
        # Cached images are shared by stores of one folder version: a rewritten folder has a new index.json.
        st = (self.folder / "index.json").stat()
        self._key = f"{self.folder.resolve()}@{st.st_ino}:{st.st_mtime_ns}"

    @property
    def scan_id(self) -> str:
        return self.index.scan_id

    @property
    def mode(self) -> str:
        return self.index.mode

    @property
    def frame_ids(self) -> list[int]:
        return list(self.index.frame_ids)

    def __len__(self) -> int:
        return self.index.count

    def __iter__(self) -> Iterator[Frame]:
        for i in range(len(self)):
            yield self[i]

    @property
    def poses(self) -> list[Pose]:
        """Camera-to-world pose of every frame, in order (read once)."""
        with self._lock:
            if self._poses is None:
                self._poses = [self._read_pose(f) for f in self.index.frame_ids]
            return list(self._poses)

    def _read_pose(self, fid: int) -> Pose:
        p = frame_path(self.folder, fid, "pose.txt")
        try:
            return Pose.from_matrix(np.loadtxt(p).reshape(4, 4))
        except FileNotFoundError:
            raise MemoryStoreError(f"{p}: missing file") from None
        except (ValueError, PoseError) as e:
            raise MemoryStoreError(f"{p}: corrupt pose ({e})") from e

    def _index(self, i: int) -> int:
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"memory {self.folder}: frame index {i} out of range 0..{n - 1}")
        return i % n

    def __getitem__(self, i: int) -> MemoryFrame:
        i = self._index(i)
        with self._lock:
            frame = self._frames.get(i)
        if frame is None:
            frame = MemoryFrame(_Source(self, i, 1), self.poses[i], self.intrinsics, self.index.frame_ids[i],
                                self.scan_id)
            with self._lock:
                frame = self._frames.setdefault(i, frame)
        return frame

    def preview(self, i: int) -> MemoryFrame:
        """Frame ``i`` at 1/``PREVIEW_STRIDE`` resolution (lazy)."""
        return self[i].preview()

    def truth(self, i: int) -> np.ndarray:
        """The instance image of frame ``i`` (the evaluator's channel reads it through this)."""
        return self.layer("truth", self._index(i), 1)

    # -- pixels -------------------------------------------------------------------
    def layer(self, name: str, i: int, level: int = 1) -> np.ndarray:
        """One image of frame ``i``: ``rgb`` (H, W, 3) uint8, ``depth`` (H, W) float32 metres or ``truth``
        (H, W) int32, at full resolution (``level`` 1) or as its preview (``PREVIEW_STRIDE``)."""
        if level == 1:
            return self.cache.get((self._key, name, i), lambda: self._decode(name, i))
        if self.has_thumbnails():
            # One frame's thumbnail, read from its place in the stack file: episodes on two
            # 300-frame memories at once would evict and reload whole stacks (165 MB each).
            small = self.cache.get((self._key, "thumb:" + name, i), lambda: self._read_thumb(name, i))
            out = _expand(name, small)  # cheap at this size: not cached, the compact thumbnail is
            out.setflags(write=False)
            return out
        return self.cache.get((self._key, f"preview:{name}", i), lambda: subsample(self.layer(name, i), level))

    def _decode(self, name: str, i: int) -> np.ndarray:
        limits.check("reading memory")
        p = frame_path(self.folder, self.index.frame_ids[i], LAYERS[name])
        try:
            with Image.open(p) as im:
                arr = np.array(im.convert("RGB") if name == "rgb" else im)
        except FileNotFoundError:
            raise MemoryStoreError(f"{p}: missing file") from None
        except OSError as e:  # PIL: truncated / unidentified image
            raise MemoryStoreError(f"{p}: corrupt image ({e})") from e
        if arr.shape[:2] != self.intrinsics.shape:
            raise MemoryStoreError(f"{p}: image size {arr.shape[:2]} != intrinsics {self.intrinsics.shape}")
        self.reads[name] += 1
        if name == "depth":
            return arr.astype(np.float32) / np.float32(1000.0)
        if name == "truth":
            return arr.astype(np.int32)
        return arr

    # -- thumbnails -----------------------------------------------------------------
    def has_thumbnails(self) -> bool:
        """Whether the folder's thumbnail files match its frames (checked once)."""
        if self._thumbs is None:
            self._thumbs = thumbnails_ok(self.folder, self.index.frame_ids, self.intrinsics)
            if not self._thumbs:
                log.warning("%s: no thumbnails (an older build); previews are made from full frames, which "
                            "is slower. Re-run `cgb build` on the benchmark to add them.", self.folder)
        return self._thumbs

    def _thumb_layout(self, name: str) -> tuple[Path, int, tuple[int, ...], np.dtype]:
        """Where frame thumbnails sit in ``name``'s stack file: (path, data offset, frame shape, dtype)."""
        hit = self._layouts.get(name)
        if hit is not None:
            return hit
        p = self.folder / THUMB_FILES[name]
        try:
            with open(p, "rb") as f:
                version = np.lib.format.read_magic(f)
                if version == (1, 0):
                    shape, fortran, dtype = np.lib.format.read_array_header_1_0(f)
                elif version == (2, 0):
                    shape, fortran, dtype = np.lib.format.read_array_header_2_0(f)
                else:
                    raise ValueError(f"npy format version {version} not supported")
                offset = f.tell()
            size = p.stat().st_size
        except (OSError, ValueError) as e:
            raise MemoryStoreError(f"{p}: unreadable thumbnails ({e})") from e
        k = preview_intrinsics(self.intrinsics, PREVIEW_STRIDE)
        if tuple(shape[:3]) != (len(self), k.height, k.width) or fortran or dtype.hasobject:
            raise MemoryStoreError(f"{p}: shape {shape} != ({len(self)}, {k.height}, {k.width}, ...)")
        if size < offset + int(np.prod(shape)) * dtype.itemsize:
            raise MemoryStoreError(f"{p}: truncated thumbnails ({size} bytes for shape {shape})")
        self.reads["thumbs:" + name] += 1
        return self._layouts.setdefault(name, (p, offset, tuple(shape[1:]), dtype))

    def _read_thumb(self, name: str, i: int) -> np.ndarray:
        """Frame ``i``'s thumbnail, compact (uint8 / uint16 millimetres / uint16 ids)."""
        p, offset, shape, dtype = self._thumb_layout(name)
        count = int(np.prod(shape))
        try:
            a = np.fromfile(p, dtype=dtype, count=count, offset=offset + i * count * dtype.itemsize)
        except (OSError, ValueError) as e:
            raise MemoryStoreError(f"{p}: unreadable thumbnails ({e})") from e
        if a.size != count:
            raise MemoryStoreError(f"{p}: truncated thumbnails (frame {i})")
        self.reads["thumb:" + name] += 1
        return a.reshape(shape)

    def __repr__(self) -> str:
        return f"MemoryStore({str(self.folder)!r}, frames={len(self)})"


def _expand(name: str, a: np.ndarray) -> np.ndarray:
    """A thumbnail as a ``Frame`` layer: depth in metres (float32), ids as int32, colour copied."""
    if name == "depth":
        return a.astype(np.float32) / np.float32(1000.0)
    if name == "truth":
        return a.astype(np.int32)
    return np.array(a)

