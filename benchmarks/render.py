"""Renderer speed, side by side: ours (moderngl/EGL) vs pyrender (EGL) vs Open3D ray casting.

Every backend renders the same poses of the same ~300k-triangle synthetic room
and produces RGB + z-depth + instance ids per frame; each runs in its own
spawned process (GL libraries do not share a process well). Prints median ms
per frame at 1296x968 and 640x480 and the ratio to ours, then times writing
200 memory frames end to end.

    .venv/bin/python benchmarks/render.py [--poses 20] [--detail 4] [--memory 200]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

SIZES = ((1296, 968), (640, 480))


def load_scan(detail: int):
    try:
        from cgb.scenes.synthetic.generator import generate_scene

        return generate_scene(0, detail=detail, n_rescans=0).reference
    except ImportError:  # no generator: a subdivided box room of ~300k triangles
        from cgb.render.testing import box_room

        return box_room(subdiv=48)


def bench_poses(scan, n: int):
    from cgb.benchmark.trajectory import scan_trajectory

    traj = scan_trajectory(scan, seed=0)
    return [traj[i] for i in np.linspace(0, len(traj) - 1, n).astype(int)]


def _time(fn, poses) -> float:
    fn(poses[0])  # warm-up (shader compile, first upload)
    ts = []
    for p in poses:
        t = time.perf_counter()
        fn(p)
        ts.append(time.perf_counter() - t)
    return 1000 * statistics.median(ts)


def run_ours(detail: int, n: int) -> dict:
    from cgb.geometry import Intrinsics
    from cgb.render import Renderer

    scan = load_scan(detail)
    poses = bench_poses(scan, n)
    out = {"triangles": len(scan.mesh.faces)}
    for w, h in SIZES:
        r = Renderer(scan, Intrinsics.scannet().scaled(w, h))
        out[(w, h)] = _time(r.render, poses)
        r.release()
    return out


def run_pyrender(detail: int, n: int) -> dict:
    os.environ["PYOPENGL_PLATFORM"] = "egl"
    import pyrender
    import trimesh

    from cgb.geometry import Intrinsics

    scan = load_scan(detail)
    poses = bench_poses(scan, n)
    mesh, fid = scan.mesh, scan.mesh.face_object_ids
    scene = pyrender.Scene(bg_color=[255, 255, 255, 255], ambient_light=[1.0, 1.0, 1.0])
    seg_map = {}
    for oid in np.unique(fid):  # one node per object, for pyrender's segmentation pass
        faces = mesh.faces[fid == oid]
        tm = trimesh.Trimesh(mesh.vertices, faces, vertex_colors=mesh.vertex_colors, process=False)
        node = scene.add(pyrender.Mesh.from_trimesh(tm, smooth=False))
        seg_map[node] = np.array([oid & 255, (oid >> 8) & 255, 0], np.uint8)
    flip = np.diag([1.0, -1.0, -1.0, 1.0])  # OpenCV camera axes -> OpenGL
    out = {"triangles": len(mesh.faces)}
    for w, h in SIZES:
        k = Intrinsics.scannet().scaled(w, h)
        cam = pyrender.IntrinsicsCamera(k.fx, k.fy, k.cx, k.cy, znear=0.01, zfar=20.0)
        cam_node = scene.add(cam, pose=np.eye(4))
        r = pyrender.OffscreenRenderer(w, h)

        def frame(pose, r=r, cam_node=cam_node):
            scene.set_pose(cam_node, pose.matrix @ flip)
            rgb, depth = r.render(scene, flags=pyrender.RenderFlags.FLAT)
            seg, _ = r.render(scene, flags=pyrender.RenderFlags.SEG, seg_node_map=seg_map)
            return rgb, depth, seg[..., 0].astype(np.int32) | (seg[..., 1].astype(np.int32) << 8)

        out[(w, h)] = _time(frame, poses)
        r.delete()
        scene.remove_node(cam_node)
    return out


def run_open3d(detail: int, n: int) -> dict:
    import open3d as o3d

    from cgb.geometry import Intrinsics

    scan = load_scan(detail)
    poses = bench_poses(scan, n)
    mesh = scan.mesh
    rc = o3d.t.geometry.RaycastingScene()
    rc.add_triangles(o3d.core.Tensor(mesh.vertices), o3d.core.Tensor(mesh.faces.astype(np.uint32)))
    fid, faces, colors = mesh.face_object_ids, mesh.faces, mesh.vertex_colors.astype(np.float32)
    out = {"triangles": len(faces)}
    for w, h in SIZES:
        k = Intrinsics.scannet().scaled(w, h)
        kt = o3d.core.Tensor(k.K)

        def frame(pose, k=k, kt=kt):
            rays = o3d.t.geometry.RaycastingScene.create_rays_pinhole(
                kt, o3d.core.Tensor(pose.inverse().matrix), k.width, k.height)
            ans = rc.cast_rays(rays)
            t = ans["t_hit"].numpy()
            prim = ans["primitive_ids"].numpy()
            uv = ans["primitive_uvs"].numpy()
            hit = np.isfinite(t)
            dz = rays.numpy()[..., 3:] @ pose.forward  # ray direction's optical-axis component
            depth = np.where(hit, t * dz, 0).astype(np.float32)
            p = np.where(hit, prim, 0)
            ids = np.where(hit, fid[p], 0)
            c = faces[p]
            a, b = uv[..., :1], uv[..., 1:]
            rgb = (1 - a - b) * colors[c[..., 0]] + a * colors[c[..., 1]] + b * colors[c[..., 2]]
            rgb[~hit] = 255
            return rgb.astype(np.uint8), depth, ids

        out[(w, h)] = _time(frame, poses)
    return out


def run_memory(detail: int, n_frames: int) -> dict:
    from cgb.benchmark.trajectory import scan_trajectory
    from cgb.geometry import Intrinsics
    from cgb.memory.writer import write_memory

    out = {}
    for name, d in (("synthetic room (detail 1)", 1), (f"synthetic room (detail {detail})", detail)):
        scan = load_scan(d)
        poses = scan_trajectory(scan, seed=0)
        poses = (poses * (1 + n_frames // len(poses)))[:n_frames]
        with tempfile.TemporaryDirectory(prefix="cgb-mem-") as tmp:
            t = time.perf_counter()
            write_memory(scan, Path(tmp), poses, Intrinsics.scannet(), progress=False)
            out[name] = (len(scan.mesh.faces), time.perf_counter() - t)
    return out


def _call(name: str, *args):
    return globals()[name](*args)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=20)
    ap.add_argument("--detail", type=int, default=4, help="generator detail (4: ~280k triangles)")
    ap.add_argument("--memory", type=int, default=200, help="memory frames to time (0: skip)")
    args = ap.parse_args()
    spawn = mp.get_context("spawn")
    results = {}
    for label, fn in (("ours (moderngl EGL)", "run_ours"), ("pyrender (EGL)", "run_pyrender"),
                      ("open3d RaycastingScene", "run_open3d")):
        with spawn.Pool(1) as pool:
            try:
                results[label] = pool.apply(_call, (fn, args.detail, args.poses))
            except ImportError as e:
                print(f"{label}: skipped ({e})")
    ours = results["ours (moderngl EGL)"]
    print(f"\n{args.poses} poses, {ours['triangles']} triangles, RGB + depth + instance ids per frame, "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}")
    head = f"{'backend':<26}" + "".join(f"{f'{w}x{h} ms':>14}{'x ours':>8}" for w, h in SIZES)
    print(head)
    print("-" * len(head))
    for label, res in results.items():
        cells = "".join(f"{res[s]:>14.1f}{res[s] / ours[s]:>8.2f}" for s in SIZES)
        print(f"{label:<26}{cells}")
    if args.memory:
        with spawn.Pool(1) as pool:
            mem = pool.apply(_call, ("run_memory", args.detail, args.memory))
        print(f"\nmemory: {args.memory} frames at 1296x968, render + encode + write")
        for name, (tri, sec) in mem.items():
            print(f"  {name:<28} {tri:>8} triangles  {sec:6.1f} s  ({1000 * sec / args.memory:.0f} ms/frame)")


if __name__ == "__main__":
    main()
