"""Writing a memory folder (layout in ``cgb.memory.index``): ``write_memory``.

Every file is written atomically (temp file + rename), so a file that exists is
complete; a frame is complete when its four files exist and its pose and size match.
``index.json`` is the completion marker of the folder: rerunning
``write_memory`` on an unfinished folder writes only the missing frames. The
thumbnails are made from the frames' files once they are all written (so they
are exactly what ``MemoryStore`` would compute from those files; a folder
written by an older version gets them on its next ``write_memory``). Reading
is ``cgb.memory.reader.MemoryStore``: lazy, layer by layer.

Modes: ``rendered`` renders the scan's mesh at the given poses. ``real`` (3RScan
scans with ``sequence/``) stores the sequence's own colour and depth at the
sequence's poses, resampled to ``intrinsics`` (colour bilinearly from the colour
camera, depth by nearest neighbour from the depth camera; both cameras share a
centre and orientation, so this is a pure change of intrinsics and the depth
along the optical axis is unchanged; pixels outside a camera's view get colour
0 / depth 0); the instance image is rendered at the same pose.
"""

from __future__ import annotations

import io
import json
import struct
import zlib
from collections.abc import Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import numpy as np
from PIL import Image

from cgb.frame import Frame
from cgb.geometry import Intrinsics, Pose
from cgb.memory.index import (
    MODES,
    PREVIEW_STRIDE,
    SUFFIXES,
    THUMB_FILES,
    THUMB_INDEX,
    MemoryIndex,
    MemoryStoreError,
    frame_path,
    preview_intrinsics,
    subsample,
    thumbnails_ok,
)
from cgb.render import Renderer
from cgb.scenes.errors import atomic_write, clean_stale_temps
from cgb.scenes.model import Scan
from cgb.scenes.rscan.sequence import read_sequence, read_sequence_info, sequence_intrinsics

JPEG_QUALITY = 90
PNG_LEVEL = 1  # fast; depth and ids compress well anyway


def pose_text(pose: Pose) -> str:
    return "\n".join(" ".join(f"{v:.9g}" for v in row) for row in pose.matrix) + "\n"


def _frame_state(folder: Path, fid: int, pose: Pose, k: Intrinsics) -> str:
    """``done``, ``missing`` (absent, partial or unreadable: written again) or how the frame differs."""
    if not all(frame_path(folder, fid, s).is_file() for s in SUFFIXES):
        return "missing"
    try:
        m = np.loadtxt(frame_path(folder, fid, "pose.txt")).reshape(4, 4)
        with Image.open(frame_path(folder, fid, "color.jpg")) as im:
            size = im.size  # the header only
    except (OSError, ValueError):
        return "missing"
    if not np.allclose(m, pose.matrix, atol=1e-6):
        return f"frame {fid} was taken at another pose"
    if size != (k.width, k.height):
        return f"frame {fid} is {size[0]}x{size[1]}, not {k.width}x{k.height}"
    return "done"


def _folder_settings(folder: Path, k: Intrinsics, mode: str) -> list[str]:
    """How the camera (``intrinsics.txt``) and mode (``index.json``) of a folder differ from ``k``, ``mode``."""
    found: list[str] = []
    for name in ("intrinsics.txt", "index.json"):
        path = folder / name
        if not path.is_file():
            continue
        try:
            d = json.loads(path.read_text(encoding="utf-8"))
            old_k = Intrinsics.from_dict(d if name == "intrinsics.txt" else d["intrinsics"])
            old_mode = d.get("mode", mode)
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
            found.append(f"{name} unreadable ({type(e).__name__})")
            continue
        if old_k != k:
            found.append(f"camera {old_k.width}x{old_k.height} fx {old_k.fx:g}, not {k.width}x{k.height} fx {k.fx:g}")
        if old_mode != mode:
            found.append(f"mode {old_mode}, not {mode}")
    return list(dict.fromkeys(found))


def folder_conflicts(folder: Path, scan: Scan, poses: Sequence[Pose], intrinsics: Intrinsics,
                     mode: str = "rendered") -> list[str]:
    """How the frames already in ``folder`` differ from what ``write_memory`` with these arguments
    would write: camera, mode, and per frame image size and pose (empty: a resume keeps them)."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    found = _folder_settings(folder, intrinsics, mode)
    for fid, pose in _plan(scan, poses, mode):
        state = _frame_state(folder, fid, pose, intrinsics)
        if state not in ("done", "missing"):
            found.append(state)
            break
    return found


def _encode_jpeg(rgb: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, "JPEG", quality=JPEG_QUALITY)
    return buf.getvalue()


def encode_png16(a: np.ndarray) -> bytes:
    """A 16-bit greyscale PNG of (H, W) uint16 ``a``: "Up" row filter, zlib level 1.

    About twice as fast as PIL for 16-bit images (no per-pixel byte swapping in
    Python-level loops, and the Up filter suits smooth depth); readable by any PNG reader.
    """
    a = np.asarray(a)
    if a.ndim != 2 or a.dtype != np.uint16:
        raise ValueError(f"encode_png16: need (H, W) uint16, got {a.shape} {a.dtype}")
    h, w = a.shape
    raw = a.astype(">u2").view(np.uint8).reshape(h, 2 * w)
    rows = np.empty((h, 2 * w + 1), np.uint8)
    rows[:, 0] = 2  # filter type Up: each byte minus the byte above it (mod 256)
    rows[0, 1:] = raw[0]
    np.subtract(raw[1:], raw[:-1], out=rows[1:, 1:])

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    header = struct.pack(">IIBBBBB", w, h, 16, 0, 0, 0, 0)  # 16-bit greyscale, no interlace
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header)
            + chunk(b"IDAT", zlib.compress(rows.tobytes(), PNG_LEVEL)) + chunk(b"IEND", b""))


def save_frame(folder: Path, frame: Frame, frame_id: int) -> None:
    """Encode and atomically write the four files of one frame (pose last)."""
    if frame.truth is None:
        raise ValueError(f"frame {frame_id}: memory frames need an instance image")
    if frame.truth.max(initial=0) > 65535 or frame.truth.min(initial=0) < 0:
        raise ValueError(f"frame {frame_id}: object ids must fit 16 bits for instance.png")
    mm = np.rint(frame.depth.astype(np.float64) * 1000.0)
    mm[(mm > 65535) | ~np.isfinite(mm)] = 0  # out of 16-bit range: no hit
    atomic_write(frame_path(folder, frame_id, "color.jpg"), _encode_jpeg(frame.rgb))
    atomic_write(frame_path(folder, frame_id, "depth.png"), encode_png16(mm.astype(np.uint16)))
    atomic_write(frame_path(folder, frame_id, "instance.png"), encode_png16(frame.truth.astype(np.uint16)))
    atomic_write(frame_path(folder, frame_id, "pose.txt"), pose_text(frame.pose))


def _real_frame(scan: Scan, index: int, pose: Pose, k: Intrinsics, truth: np.ndarray) -> Frame:
    """The sequence's colour and depth of frame ``index`` resampled to intrinsics ``k``."""
    d = scan.sequence_dir
    color_p, depth_p = d / f"frame-{index:06d}.color.jpg", d / f"frame-{index:06d}.depth.pgm"
    for p in (color_p, depth_p):
        if not p.is_file():
            raise MemoryStoreError(f"{p}: missing file")
    with Image.open(color_p) as im:
        rgb = np.asarray(im.convert("RGB"), dtype=np.float32)
    with Image.open(depth_p) as im:
        raw = np.asarray(im, dtype=np.float64)
    shift = float(read_sequence_info(scan).get("m_depthShift", 1000) or 1000)
    kc, kd = sequence_intrinsics(scan, "color"), sequence_intrinsics(scan, "depth")
    if rgb.shape[:2] != kc.shape:
        kc = kc.scaled(rgb.shape[1], rgb.shape[0])
    if raw.shape != kd.shape:
        kd = kd.scaled(raw.shape[1], raw.shape[0])
    rays = k.pixel_rays()  # same camera centre: a pixel maps to the same ray in every camera
    # Colour, bilinear.
    uc, vc = kc.fx * rays[..., 0] + kc.cx, kc.fy * rays[..., 1] + kc.cy
    inside = (uc >= 0) & (uc <= kc.width - 1) & (vc >= 0) & (vc <= kc.height - 1)
    u0 = np.clip(np.floor(uc).astype(int), 0, kc.width - 2)
    v0 = np.clip(np.floor(vc).astype(int), 0, kc.height - 2)
    fu, fv = (uc - u0)[..., None], (vc - v0)[..., None]
    col = ((1 - fu) * (1 - fv) * rgb[v0, u0] + fu * (1 - fv) * rgb[v0, u0 + 1]
           + (1 - fu) * fv * rgb[v0 + 1, u0] + fu * fv * rgb[v0 + 1, u0 + 1])
    col[~inside] = 0
    # Depth, nearest neighbour (never blend across edges).
    ud = np.rint(kd.fx * rays[..., 0] + kd.cx).astype(int)
    vd = np.rint(kd.fy * rays[..., 1] + kd.cy).astype(int)
    ok = (ud >= 0) & (ud < kd.width) & (vd >= 0) & (vd < kd.height)
    depth = np.zeros(k.shape, np.float32)
    depth[ok] = raw[vd[ok], ud[ok]] / shift
    return Frame(np.clip(col + 0.5, 0, 255).astype(np.uint8), depth, pose, k, truth, index, scan.id)


def _plan(scan: Scan, poses: Sequence[Pose], mode: str) -> list[tuple[int, Pose]]:
    if mode == "rendered":
        return list(enumerate(poses))
    if mode == "real":
        seq = read_sequence(scan, skip_bad=True)
        if poses and len(poses) != len(seq):
            raise ValueError(f"real memory of {scan.id}: got {len(poses)} poses but the sequence has "
                             f"{len(seq)} frames; pass [] or the sequence's own poses")
        return seq
    raise ValueError(f"memory mode must be one of {MODES}, got {mode!r}")


def write_memory(
    scan: Scan,
    out_dir: Path,
    poses: Sequence[Pose],
    intrinsics: Intrinsics,
    *,
    progress: bool = True,
    mode: str = "rendered",
    workers: int = 2,
) -> MemoryIndex:
    """Render (or copy, in ``real`` mode) ``scan``'s frames at ``poses`` into ``out_dir``.

    Resumable: complete frames already on disk are kept when their pose and
    image size match and the folder's camera and mode are these (otherwise
    they are written again; ``folder_conflicts`` says beforehand). The GL thread renders
    while ``workers`` threads encode and write (PIL releases the GIL). Returns the
    index that was written last.
    """
    from tqdm import tqdm


    out_dir = Path(out_dir)
    plan = _plan(scan, poses, mode)
    if not plan:
        raise ValueError(f"memory of {scan.id}: no poses")
    out_dir.mkdir(parents=True, exist_ok=True)
    clean_stale_temps(out_dir)  # frames a killed build was writing
    index = MemoryIndex(out_dir, scan.id, mode, tuple(int(f) for f, _ in plan), intrinsics)
    if _folder_settings(out_dir, intrinsics, mode):
        # Another camera or mode: no old frame may survive, not even one an interruption would leave.
        (out_dir / "index.json").unlink(missing_ok=True)
        for old in out_dir.glob("frame-*"):
            old.unlink()
    atomic_write(out_dir / "intrinsics.txt", json.dumps(intrinsics.to_dict(), indent=1) + "\n")
    todo = [(f, p) for f, p in plan if _frame_state(out_dir, f, p, intrinsics) != "done"]
    if todo:
        # The folder is about to change: it is incomplete until a new index is written.
        (out_dir / "index.json").unlink(missing_ok=True)
        renderer = Renderer(scan, intrinsics, min_depth=0.0 if mode == "real" else 0.1)
        pending: list[Future] = []
        with ThreadPoolExecutor(max_workers=max(1, workers)) as pool, \
                tqdm(total=len(plan), initial=len(plan) - len(todo), disable=not progress,
                     desc=f"memory {scan.id}", unit="frame") as bar:
            try:
                for fid, pose in todo:
                    frame = renderer.render(pose, fid)
                    if mode == "real":
                        frame = _real_frame(scan, fid, pose, intrinsics, frame.truth)
                    while len(pending) >= 2 * max(1, workers):  # bound memory held by queued frames
                        pending.pop(0).result()
                        bar.update()
                    pending.append(pool.submit(save_frame, out_dir, frame, fid))
                for fut in pending:
                    fut.result()
                    bar.update()
            finally:
                for fut in pending:
                    fut.cancel()
                renderer.release()
    if todo or not thumbnails_ok(out_dir, index.frame_ids, intrinsics):
        (out_dir / "index.json").unlink(missing_ok=True)
        write_thumbnails(out_dir, index.frame_ids, intrinsics, workers=workers)
    atomic_write(out_dir / "index.json", json.dumps(index.to_json(), indent=1) + "\n")
    return index


def write_thumbnails(folder: Path, frame_ids: Sequence[int], intrinsics: Intrinsics, *, workers: int = 2) -> None:
    """Write the thumbnail files of ``folder`` from its frames' files (``thumbs.json`` last)."""
    folder = Path(folder)
    (folder / THUMB_INDEX).unlink(missing_ok=True)
    s = PREVIEW_STRIDE
    t = preview_intrinsics(intrinsics, s)

    def read(fid: int) -> list[np.ndarray]:
        out = []
        for suffix in ("color.jpg", "depth.png", "instance.png"):
            p = frame_path(folder, fid, suffix)
            try:
                with Image.open(p) as im:
                    a = np.asarray(im.convert("RGB") if suffix == "color.jpg" else im)
            except OSError as e:
                raise MemoryStoreError(f"{p}: unreadable image ({e})") from e
            if a.shape[:2] != intrinsics.shape:
                raise MemoryStoreError(f"{p}: image size {a.shape[:2]} != intrinsics {intrinsics.shape}")
            out.append(subsample(a, s).astype(np.uint8 if suffix == "color.jpg" else np.uint16))
        return out

    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        parts = list(pool.map(read, frame_ids))
    shapes = {"rgb": (0, t.height, t.width, 3), "depth": (0, t.height, t.width), "truth": (0, t.height, t.width)}
    for k, name in enumerate(("rgb", "depth", "truth")):
        dtype = np.uint8 if name == "rgb" else np.uint16
        stack = np.stack([p[k] for p in parts]) if parts else np.zeros(shapes[name], dtype)
        buf = io.BytesIO()
        np.save(buf, stack, allow_pickle=False)
        atomic_write(folder / THUMB_FILES[name], buf.getvalue())
    meta = {"stride": s, "width": t.width, "height": t.height, "frame_ids": [int(f) for f in frame_ids]}
    atomic_write(folder / THUMB_INDEX, json.dumps(meta) + "\n")

