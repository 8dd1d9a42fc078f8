"""Memory store: round trip, resume, atomic failure, errors and the real-images mode."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from PIL import Image

import cgb.scenes.errors as errors
from cgb.geometry import Intrinsics, pose_from_yaw_pitch
from cgb.memory import writer as mem
from cgb.memory.index import MemoryStoreError, read_index
from cgb.memory.reader import MemoryStore
from cgb.memory.writer import write_memory
from cgb.render import Renderer
from cgb.render.testing import box_room

K = Intrinsics.scannet().scaled(96, 72)


def _poses(n: int = 5):
    return [pose_from_yaw_pitch((0.1 * i, -0.5, 1.4), math.radians(60 + 25 * i), -0.3) for i in range(n)]


def test_round_trip(tmp_path):
    scan = box_room()
    poses = _poses()
    index = write_memory(scan, tmp_path, poses, K, progress=False)
    assert index.count == 5 and index.frame_ids == (0, 1, 2, 3, 4)
    meta = json.loads((tmp_path / "index.json").read_text())
    assert meta["scan_id"] == scan.id and meta["mode"] == "rendered" and meta["count"] == 5
    store = MemoryStore(tmp_path)
    assert len(store) == 5 and store.frame_ids == [0, 1, 2, 3, 4] and store.intrinsics == K
    ref = Renderer(scan, K)
    for i, frame in enumerate(store):
        want = ref.render(poses[i])
        assert frame.pose.allclose(poses[i], atol=1e-6)
        assert np.array_equal(frame.truth, want.truth)
        assert np.abs(frame.depth - want.depth).max() <= 0.0005 + 1e-6  # millimetre rounding
        assert np.abs(frame.rgb.astype(int) - want.rgb).mean() < 4  # JPEG
        assert frame.scan_id == scan.id and frame.frame_id == i
    raw = np.asarray(Image.open(tmp_path / "frame-000002.depth.png"))
    assert raw.dtype == np.uint16
    assert store[-1].frame_id == 4
    assert store[1] is store[1]  # cached
    with pytest.raises(ValueError):
        store[1].depth[0, 0] = 1.0  # cached arrays are read-only
    with pytest.raises(IndexError):
        store[5]
    assert len(store.poses) == 5


def test_resume_skips_finished_frames(tmp_path, monkeypatch):
    scan = box_room()
    write_memory(scan, tmp_path, _poses(3), K, progress=False)
    calls = []
    real = mem.save_frame
    monkeypatch.setattr(mem, "save_frame", lambda folder, frame, fid: (calls.append(fid), real(folder, frame, fid)))
    write_memory(scan, tmp_path, _poses(5), K, progress=False)
    assert sorted(calls) == [3, 4]
    (tmp_path / "frame-000001.instance.png").unlink()  # an unfinished frame
    calls.clear()
    write_memory(scan, tmp_path, _poses(5), K, progress=False)
    assert calls == [1]
    assert len(MemoryStore(tmp_path)) == 5


def test_failed_write_leaves_no_partial_file(tmp_path, monkeypatch):
    scan = box_room()
    real_replace = errors.os.replace
    count = {"n": 0}

    def flaky(src, dst):
        count["n"] += 1
        if count["n"] == 7:  # a write in the middle of frame 1
            raise OSError("disk full (simulated)")
        return real_replace(src, dst)

    monkeypatch.setattr(errors.os, "replace", flaky)
    with pytest.raises(OSError, match="simulated"):
        write_memory(scan, tmp_path, _poses(4), K, progress=False, workers=1)
    names = [p.name for p in tmp_path.iterdir()]
    assert not [n for n in names if n.endswith(".tmp")]
    assert "index.json" not in names
    with pytest.raises(MemoryStoreError, match="index.json"):
        MemoryStore(tmp_path)
    monkeypatch.setattr(errors.os, "replace", real_replace)
    write_memory(scan, tmp_path, _poses(4), K, progress=False)  # resumes
    assert len(MemoryStore(tmp_path)) == 4


def test_missing_and_corrupt_files_are_named(tmp_path):
    write_memory(box_room(), tmp_path, _poses(2), K, progress=False)
    (tmp_path / "frame-000001.color.jpg").write_bytes(b"not a jpeg")
    (tmp_path / "frame-000000.depth.png").unlink()
    store = MemoryStore(tmp_path)
    frame0, frame1 = store[0], store[1]  # lazy: nothing read yet
    with pytest.raises(MemoryStoreError, match="frame-000000.depth.png"):
        _ = frame0.depth
    with pytest.raises(MemoryStoreError, match="frame-000001.color.jpg"):
        _ = frame1.rgb
    (tmp_path / "index.json").write_text("{")
    with pytest.raises(MemoryStoreError, match="index.json: corrupt"):
        read_index(tmp_path)


def test_bad_mode_and_empty_poses(tmp_path):
    with pytest.raises(ValueError, match="mode"):
        write_memory(box_room(), tmp_path, _poses(1), K, mode="painted", progress=False)
    with pytest.raises(ValueError, match="no poses"):
        write_memory(box_room(), tmp_path, [], K, progress=False)


def test_real_mode_resamples_sequence_frames(tmp_path):
    scan = box_room()
    scan.path = tmp_path / "scan"
    seq = scan.path / "sequence"
    seq.mkdir(parents=True)
    kc, kd = Intrinsics(120, 90, 100.0, 100.0, 59.5, 44.5), Intrinsics(60, 45, 50.0, 50.0, 29.5, 22.0)
    (seq / "_info.txt").write_text(
        f"m_colorWidth = {kc.width}\nm_colorHeight = {kc.height}\nm_depthWidth = {kd.width}\n"
        f"m_depthHeight = {kd.height}\nm_depthShift = 1000\n"
        f"m_calibrationColorIntrinsic = {' '.join(map(str, np.pad(kc.K, ((0, 1), (0, 1))).ravel()))}\n"
        f"m_calibrationDepthIntrinsic = {' '.join(map(str, np.pad(kd.K, ((0, 1), (0, 1))).ravel()))}\n"
    )
    r_c, r_d = Renderer(scan, kc, min_depth=0.0), Renderer(scan, kd, min_depth=0.0)
    poses = _poses(2)
    for i, p in enumerate(poses):
        Image.fromarray(r_c.render(p).rgb).save(seq / f"frame-{i:06d}.color.jpg", quality=95)
        mm = np.rint(r_d.render(p).depth * 1000).astype(np.uint16)
        Image.fromarray(mm).save(seq / f"frame-{i:06d}.depth.pgm")
        np.savetxt(seq / f"frame-{i:06d}.pose.txt", p.matrix)
    out = tmp_path / "mem"
    index = write_memory(scan, out, [], K, mode="real", progress=False)
    assert index.mode == "real" and index.count == 2
    store = MemoryStore(out)
    want = Renderer(scan, K, min_depth=0.0).render(poses[1])
    got = store[1]
    both = (got.depth > 0) & (want.depth > 0)
    assert both.mean() > 0.8
    assert np.median(np.abs(got.depth[both] - want.depth[both])) < 0.05
    assert np.array_equal(got.truth, want.truth)
    assert np.abs(got.rgb.astype(int) - want.rgb).mean() < 25


def test_png16_encoder_round_trips_through_pil():
    from io import BytesIO

    rng = np.random.default_rng(0)
    for a in (rng.integers(0, 65536, (7, 5)).astype(np.uint16), np.zeros((1, 1), np.uint16),
              np.full((3, 4), 65535, np.uint16)):
        back = np.asarray(Image.open(BytesIO(mem.encode_png16(a))))
        assert back.dtype == np.uint16 and np.array_equal(back, a)
    with pytest.raises(ValueError):
        mem.encode_png16(np.zeros((2, 2), np.int32))


def test_rewriting_with_other_poses_invalidates_the_index_first(tmp_path, monkeypatch):
    scan = box_room()
    write_memory(scan, tmp_path, _poses(3), K, progress=False)
    moved = [p.translated_local((0, 0, -0.1)) for p in _poses(3)]

    def boom(*a, **k):
        raise OSError("simulated")

    monkeypatch.setattr(mem, "save_frame", boom)
    with pytest.raises(OSError):
        write_memory(scan, tmp_path, moved, K, progress=False)
    assert not (tmp_path / "index.json").exists()
    monkeypatch.undo()
    write_memory(scan, tmp_path, moved, K, progress=False)
    assert MemoryStore(tmp_path).poses[2].allclose(moved[2], atol=1e-6)
