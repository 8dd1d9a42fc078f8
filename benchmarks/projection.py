"""Time the 2D -> 3D projection and the 48-frame stitching; compare with Open3D.

Usage: ``.venv/bin/python benchmarks/projection.py [--size 1296x968] [--reps 5]``

Frames are rendered from a synthetic room (``cgb.scenes.synthetic``; the box
room of ``cgb.render.testing`` when that is missing) with the ScanNet camera;
the masks are the truth masks of the largest visible objects (what a perfect
segmenter returns). Projection = denoise + back-project + random 10%
downsample + statistical outlier removal (k 5, std 1.0) + box, as the
methods run it (``cgb.methods.projection``). Open3D, the peer, does
back-projection (``PointCloud.create_from_depth_image``), the same downsample
and ``remove_statistical_outlier`` and the box; it has no depth denoising,
so ours is also timed without it for a like-for-like ratio. Goals (issue 7):
projection <= 50 ms per frame, stitching <= 200 ms per 48 frames (the paper
reports 0.7 s and 9.7 s).

A second table measures what depth denoising keeps of rendered objects and
surfaces, for the stated 10 mm rule and our planar-aware default (see
``cgb.methods.depth``).
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np

from cgb.frame import Frame
from cgb.geometry import Intrinsics, pose_from_yaw_pitch
from cgb.methods.depth import denoise_depth, depth_edge_mask
from cgb.methods.projection import box_of, clean_cloud, erode_px_for, mask_to_points, refine_mask


def best_ms(fn: Callable[[], object], reps: int) -> float:
    """Fastest of ``reps`` timed calls after a warm-up, in ms (robust to other load on the machine)."""
    fn()
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1000)
    return min(times)


def scene_and_poses(seed: int = 3):
    """A scan and 8 views around the room centre (yaw steps of 45 degrees, pitched 20 degrees down)."""
    try:
        from cgb.scenes.synthetic.generator import generate_scene

        scan = generate_scene(seed, n_rescans=0).reference
    except ImportError:
        from cgb.render.testing import box_room

        scan = box_room()
    c = scan.room_bounds.center
    eye = (float(c[0]), float(c[1]), 1.4)
    poses = [pose_from_yaw_pitch(eye, np.radians(45 * i), np.radians(-20)) for i in range(8)]
    return scan, poses


def object_masks(frame: Frame, objects: set[int], per_frame: int = 2) -> list[np.ndarray]:
    """Truth masks of the largest visible non-structure objects (>= 2000 px)."""
    ids, counts = np.unique(frame.truth, return_counts=True)
    ranked = [i for _, i in sorted(zip(-counts, ids, strict=True)) if int(i) in objects]
    masks = [frame.truth == i for i in ranked[:per_frame]]
    return [m for m in masks if m.sum() >= 2000]


def ours(frame: Frame, mask: np.ndarray, denoise: bool = True):
    pts = mask_to_points(frame, mask, denoise=denoise)
    return box_of(clean_cloud(pts))


def open3d_peer(o3d, frame: Frame, mask: np.ndarray):
    k = frame.intrinsics
    depth = np.where(mask, frame.depth, 0).astype(np.float32)
    intr = o3d.camera.PinholeCameraIntrinsic(k.width, k.height, k.fx, k.fy, k.cx, k.cy)
    pcd = o3d.geometry.PointCloud.create_from_depth_image(
        o3d.geometry.Image(depth), intr, frame.pose.inverse().matrix, depth_scale=1.0, depth_trunc=1000.0
    )
    pcd = pcd.random_down_sample(0.1)
    pcd, _ = pcd.remove_statistical_outlier(nb_neighbors=5, std_ratio=1.0)
    return pcd.get_axis_aligned_bounding_box()


def timing_table(frames: list[Frame], objects: set[int], reps: int) -> None:
    try:
        import open3d as o3d
    except ImportError:
        o3d = None
    jobs = [(f, m) for f in frames for m in object_masks(f, objects)]
    rows: dict[str, list[float]] = {}

    def add(name: str, fn: Callable[[], object]) -> None:
        rows.setdefault(name, []).append(best_ms(fn, reps))

    pixels = []
    for f, m in jobs:
        pixels.append(int(m.sum()))
        refined = refine_mask(m, erode_px=erode_px_for(f))
        add("denoise_depth, full frame", lambda f=f: denoise_depth(f.depth))
        add("refine_mask (erode 15 px, 2 components)", lambda f=f, m=m: refine_mask(m, erode_px=erode_px_for(f)))
        add("mask_to_points (denoise + back-project)", lambda f=f, r=refined: mask_to_points(f, r))
        pts = mask_to_points(f, refined)
        add("clean_cloud (10% + outliers) + box", lambda p=pts: box_of(clean_cloud(p)))
        add("projection total (ours)", lambda f=f, r=refined: ours(f, r))
        add("ours without denoise", lambda f=f, r=refined: ours(f, r, denoise=False))
        if o3d is not None:
            add("Open3D peer (no denoise)", lambda f=f, r=refined: open3d_peer(o3d, f, r))
    h, w = frames[0].shape
    print(f"\nProjection, {w}x{h}, {len(jobs)} object masks of {min(pixels)}..{max(pixels)} px "
          f"(median {int(np.median(pixels))}); per mask the best of {reps} calls, ms")
    print(f"{'step':44s} {'median':>8s} {'max':>8s}   (over masks)")
    for name, vals in rows.items():
        print(f"{name:44s} {statistics.median(vals):8.2f} {max(vals):8.2f}")
    if o3d is not None:
        peer = statistics.median(rows["Open3D peer (no denoise)"])
        print(f"ratio ours/Open3D: without denoise {statistics.median(rows['ours without denoise']) / peer:.2f}, "
              f"with denoise {statistics.median(rows['projection total (ours)']) / peer:.2f}")
        f, m = jobs[0]
        r = refine_mask(m, erode_px=erode_px_for(f))
        a, b = ours(f, r, denoise=False), open3d_peer(o3d, f, r)
        print(f"box check (first mask): ours {np.round(a.min, 3)}..{np.round(a.max, 3)}, "
              f"Open3D {np.round(b.get_min_bound(), 3)}..{np.round(b.get_max_bound(), 3)}")
    total = statistics.median(rows["projection total (ours)"])
    print(f"goal <= 50 ms per frame: {'met' if total <= 50 else 'NOT met'} ({total:.1f} ms)")


def stitching_table(frames: list[Frame], reps: int) -> None:
    try:
        from cgb.perception.stitching import stitch
    except ImportError:
        print("\nstitching: cgb.perception.stitching not available")
        return
    views = [frames[i % len(frames)].rgb for i in range(48)]
    ms = best_ms(lambda: stitch(views, list(range(48))), reps)
    out = stitch(views, list(range(48)))
    print(f"\nStitching 48 frames of {views[0].shape[1]}x{views[0].shape[0]} -> {len(out)} images "
          f"{[im.size for im in out]}: best of {reps} {ms:.1f} ms "
          f"(goal <= 200 ms: {'met' if ms <= 200 else 'NOT met'})")


def denoise_table(scan, poses, sizes=((1296, 968), (320, 240), (160, 120))) -> None:
    from cgb.render import Renderer

    print("\nDepth denoising: share of rendered pixels kept (mean / min over instances)")
    print(f"{'size':10s} {'rule':14s} {'objects':>13s} {'structure':>13s} {'interior':>9s} {'edge gone':>9s}")
    structure = {i for i, o in scan.objects.items() if o.is_structure}
    for w, h in sizes:
        r = Renderer(scan, Intrinsics.scannet().scaled(w, h))
        frames = [r.render(p) for p in poses]
        r.release()
        for name, kw in (("stated 10 mm", {"max_bend": None}), ("planar (ours)", {})):
            objs, struct, interior, edge_gone = [], [], [], []
            for f in frames:
                d = denoise_depth(f.depth, **kw)
                t, valid = f.truth, f.depth > 0
                same = np.zeros(t.shape, bool)
                same[:, 2:-2] = True
                for k in (-2, -1, 1, 2):
                    same[:, 2:-2] &= t[:, 2 + k : t.shape[1] - 2 + k] == t[:, 2:-2]
                for oid in np.unique(t):
                    m = (t == oid) & valid
                    if m.sum() >= 50 and oid > 0:
                        (struct if int(oid) in structure else objs).append((d[m] > 0).mean())
                interior.append((d[same & valid] > 0).mean())
                edge = depth_edge_mask(f.depth, jump=0.05) & valid & ~same
                if edge.any():
                    edge_gone.append((d[edge] == 0).mean())
            print(f"{w}x{h:<5d} {name:14s} {np.mean(objs):6.3f} {np.min(objs):6.3f} "
                  f"{np.mean(struct):6.3f} {np.min(struct):6.3f} {np.mean(interior):9.4f} {np.mean(edge_gone):9.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", default="1296x968", help="frame size WxH")
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--no-denoise-table", action="store_true")
    args = ap.parse_args()
    w, h = (int(v) for v in args.size.lower().split("x"))
    from cgb.render import Renderer

    scan, poses = scene_and_poses()
    r = Renderer(scan, Intrinsics.scannet().scaled(w, h))
    frames = [r.render(p) for p in poses]
    r.release()
    objects = {i for i, o in scan.objects.items() if not o.is_structure}
    print(f"scene {scan.id}: {len(scan.mesh.faces)} triangles, {len(objects)} objects, {len(frames)} views")
    timing_table(frames, objects, args.reps)
    stitching_table(frames, args.reps)
    if not args.no_denoise_table:
        denoise_table(scan, poses)


if __name__ == "__main__":
    main()
