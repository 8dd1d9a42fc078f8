"""3RScan RGB-D sequences: ``<scan>/sequence/`` poses, intrinsics and frames.

Files: ``_info.txt`` (``key = value`` lines; ``m_calibrationColorIntrinsic``
and ``m_calibrationDepthIntrinsic`` are 16 numbers, a row-major 4x4 K;
``m_colorWidth``/``Height``, ``m_depthWidth``/``Height``, ``m_depthShift``
(depth units per metre, default 1000)), ``frame-XXXXXX.pose.txt`` (4x4
camera-to-world in the scan's native frame, OpenCV axes, metres),
``frame-XXXXXX.color.jpg`` and ``frame-XXXXXX.depth.pgm`` (16-bit). Poses come
back in T_s: ``scan.to_standard @ pose``. Colour and depth are assumed to share
the camera centre and orientation (registered), as 3RScan provides them.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from cgb.frame import Frame
from cgb.geometry import Intrinsics, Pose, PoseError
from cgb.scenes.errors import DatasetError
from cgb.scenes.model import Scan

_POSE_RE = re.compile(r"^frame-(\d+)\.pose\.txt$")


def _sequence_dir(scan: Scan) -> Path:
    d = scan.sequence_dir
    if d is None:
        where = scan.path / "sequence" if scan.path else f"scan {scan.id}"
        raise DatasetError(where, "", "no sequence folder")
    return d


def read_sequence_info(scan: Scan) -> dict[str, str]:
    """``sequence/_info.txt`` as a dict of raw strings."""
    path = _sequence_dir(scan) / "_info.txt"
    if not path.is_file():
        raise DatasetError(path, "", "missing file")
    info = {}
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        if "=" in line:
            k, v = line.split("=", 1)
            info[k.strip()] = v.strip()
    return info


def sequence_intrinsics(scan: Scan, which: str = "color") -> Intrinsics:
    """Intrinsics of the sequence's ``color`` or ``depth`` camera from ``_info.txt``."""
    info = read_sequence_info(scan)
    path = _sequence_dir(scan) / "_info.txt"
    key = "m_calibrationColorIntrinsic" if which == "color" else "m_calibrationDepthIntrinsic"
    w_key, h_key = ("m_colorWidth", "m_colorHeight") if which == "color" else ("m_depthWidth", "m_depthHeight")
    try:
        k = np.array(info[key].split(), dtype=np.float64)
        if k.shape != (16,) or not np.all(np.isfinite(k)):
            raise ValueError(f"expected 16 finite numbers, got {k.size}")
        return Intrinsics.from_matrix(k.reshape(4, 4)[:3, :3], int(info[w_key]), int(info[h_key]))
    except KeyError as e:
        raise DatasetError(path, str(e.args[0]), "missing key") from e
    except ValueError as e:
        raise DatasetError(path, key, str(e)) from e


def read_image(path: Path, mode: str | None = None, what: str = "image") -> np.ndarray:
    """An image file as an array (``mode``: PIL mode to convert to); ``DatasetError`` if unreadable."""
    from PIL import Image

    try:
        with Image.open(path) as im:
            return np.asarray(im.convert(mode) if mode else im)
    except Image.DecompressionBombError as e:
        raise DatasetError(path, "", f"{what} too large: {str(e).split(',')[0]}") from e
    except FileNotFoundError:
        raise DatasetError(path, "", "missing file") from None
    except (OSError, ValueError, SyntaxError) as e:  # PIL: truncated, unidentified, bad chunks
        raise DatasetError(path, "", f"cannot read {what} ({e})") from e


def read_pose_file(path: Path) -> np.ndarray:
    """(4, 4) float64 from a pose text file of 16 numbers (row-major)."""
    try:
        m = np.array(path.read_text(encoding="utf-8").split(), dtype=np.float64)
    except (OSError, ValueError) as e:
        raise DatasetError(path, "pose", f"cannot read 16 numbers ({e})") from e
    if m.shape != (16,) or not np.all(np.isfinite(m)):
        raise DatasetError(path, "pose", f"expected 16 finite numbers, got {m.size}")
    return m.reshape(4, 4)


def read_sequence(scan: Scan, *, skip_bad: bool = False) -> list[tuple[int, Pose]]:
    """(frame index, camera-to-world Pose in T_s) for every pose file, sorted by index.

    ``skip_bad`` leaves out frames whose pose is unreadable or not rigid
    (3RScan has a few), otherwise they raise ``DatasetError``.
    """
    d = _sequence_dir(scan)
    out = []
    for p in d.iterdir():
        m = _POSE_RE.match(p.name)
        if not m:
            continue
        try:
            native = read_pose_file(p)
            try:
                pose = Pose.from_matrix(scan.to_standard @ native)
            except PoseError as e:
                raise DatasetError(p, "pose", str(e)) from e
        except DatasetError:
            if skip_bad:
                continue
            raise
        out.append((int(m.group(1)), pose))
    return sorted(out, key=lambda t: t[0])


def _frame_paths(scan: Scan, index: int) -> tuple[Path, Path, Path]:
    d = _sequence_dir(scan)
    stem = d / f"frame-{index:06d}"
    paths = (Path(f"{stem}.color.jpg"), Path(f"{stem}.depth.pgm"), Path(f"{stem}.pose.txt"))
    for p in paths:
        if not p.is_file():
            raise DatasetError(p, "", "missing file")
    return paths


def load_sequence_frame(scan: Scan, index: int, *, resolution: str = "depth") -> Frame:
    """One real RGB-D frame of the scan's sequence as a ``Frame`` in T_s.

    ``resolution="depth"``: the depth camera's grid, colour sampled where each
    depth pixel projects into the colour image (dense; rgb 0 outside it).
    ``resolution="color"``: the colour camera's grid, depth points splatted in
    with a z-buffer (sparse; 0 = no hit).
    """
    color_p, depth_p, pose_p = _frame_paths(scan, index)
    rgb = read_image(color_p, "RGB", "colour image").astype(np.uint8)
    raw = read_image(depth_p, None, "depth image").astype(np.float64)
    shift = float(read_sequence_info(scan).get("m_depthShift", 1000) or 1000)
    depth = (raw / shift).astype(np.float32)
    k_color, k_depth = sequence_intrinsics(scan, "color"), sequence_intrinsics(scan, "depth")
    if rgb.shape[:2] != k_color.shape:
        k_color = k_color.scaled(rgb.shape[1], rgb.shape[0])
    if depth.shape != k_depth.shape:
        k_depth = k_depth.scaled(depth.shape[1], depth.shape[0])
    try:
        pose = Pose.from_matrix(scan.to_standard @ read_pose_file(pose_p))
    except PoseError as e:
        raise DatasetError(pose_p, "pose", str(e)) from e

    pts = k_depth.backproject(depth)  # camera frame, valid pixels only
    vs, us = np.nonzero(depth > 0)
    uv, z = k_color.project(pts, Pose.identity())
    ui, vi = np.rint(uv[:, 0]).astype(np.int64), np.rint(uv[:, 1]).astype(np.int64)
    inside = (ui >= 0) & (ui < k_color.width) & (vi >= 0) & (vi < k_color.height) & (z > 0)
    if resolution == "depth":
        out_rgb = np.zeros((*depth.shape, 3), dtype=np.uint8)
        out_rgb[vs[inside], us[inside]] = rgb[vi[inside], ui[inside]]
        return Frame(out_rgb, depth, pose, k_depth, None, index, scan.id)
    if resolution == "color":
        flat = np.full(k_color.width * k_color.height, np.inf, dtype=np.float64)
        np.minimum.at(flat, vi[inside] * k_color.width + ui[inside], z[inside])
        flat[~np.isfinite(flat)] = 0.0
        return Frame(rgb, flat.reshape(k_color.shape).astype(np.float32), pose, k_color, None, index, scan.id)
    raise ValueError(f"load_sequence_frame: resolution must be 'depth' or 'color', got {resolution!r}")
