"""Renderer correctness: against trimesh's ray caster and closed-form projections."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cgb.geometry import Intrinsics, Pose, PoseError, look_at, pose_from_yaw_pitch
from cgb.render import Renderer
from cgb.render.testing import BoxSpec, box_mesh, box_room
from cgb.scenes.model import Mesh, ObjectInstance, Scan

K_SMALL = Intrinsics.scannet().scaled(96, 72)


def _poses() -> list[Pose]:
    return [
        pose_from_yaw_pitch((0, 0, 1.4), math.pi / 2, 0.0),
        pose_from_yaw_pitch((0.2, -0.5, 1.5), math.radians(60), math.radians(-30)),
        pose_from_yaw_pitch((-1.0, 1.0, 1.3), math.radians(-45), math.radians(-20)),
        look_at((1.2, -1.5, 1.6), (0.8, 1.2, 0.4)),
    ]


def _raycast(scan: Scan, k: Intrinsics, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
    trimesh = pytest.importorskip("trimesh")
    tm = trimesh.Trimesh(scan.mesh.vertices, scan.mesh.faces, process=False)
    rays_cam = k.pixel_rays().reshape(-1, 3).astype(np.float64)
    dirs = rays_cam @ pose.rotation.T
    origins = np.broadcast_to(pose.position, dirs.shape)
    inter = trimesh.ray.ray_triangle.RayMeshIntersector(tm)
    tri, ray, loc = inter.intersects_id(origins, dirs, multiple_hits=False, return_locations=True)
    depth = np.zeros(len(dirs))
    ids = np.zeros(len(dirs), dtype=np.int32)
    depth[ray] = (loc - pose.position) @ pose.forward
    ids[ray] = scan.mesh.face_object_ids[tri]
    return depth.reshape(k.shape), ids.reshape(k.shape)


def test_agrees_with_ray_caster():
    scan = box_room()
    r = Renderer(scan, K_SMALL, min_depth=0.0)
    n_hit = n_same = 0
    dz = []
    for pose in _poses():
        f = r.render(pose)
        d_ref, id_ref = _raycast(scan, K_SMALL, pose)
        hit = d_ref > 0
        assert (f.depth > 0).sum() >= 0.99 * hit.sum()
        both = hit & (f.depth > 0)
        dz.append(np.abs(f.depth[both] - d_ref[both]))
        n_hit += hit.sum()
        n_same += (f.truth[hit] == id_ref[hit]).sum()
        assert f.truth.dtype == np.int32 and f.depth.dtype == np.float32
        assert f.scan_id == scan.id
    assert np.median(np.concatenate(dz)) < 1e-3
    assert n_same / n_hit >= 0.995


def test_cube_face_projects_where_the_pinhole_formula_says():
    k = Intrinsics(160, 120, 150.0, 140.0, 80.3, 59.6)
    spec = [BoxSpec(7, "cube", (-0.23, -0.17, 2.0), (0.31, 0.13, 2.4), (200, 10, 10))]
    scan = box_room(spec)
    f = Renderer(scan, k).render(Pose.identity())  # camera at origin looking along +z (world)
    vs, us = np.nonzero(f.truth == 7)
    # The front face (z = 2) is parallel to the image: pixels whose centres fall inside it.
    u0, u1 = k.fx * -0.23 / 2 + k.cx, k.fx * 0.31 / 2 + k.cx
    v0, v1 = k.fy * -0.17 / 2 + k.cy, k.fy * 0.13 / 2 + k.cy
    assert (us.min(), us.max()) == (math.ceil(u0), math.floor(u1))
    assert (vs.min(), vs.max()) == (math.ceil(v0), math.floor(v1))
    assert np.allclose(f.depth[f.truth == 7], 2.0, atol=1e-4)
    assert np.all(f.rgb[f.truth == 0] == 255)  # white background elsewhere


def test_sees_a_wall_5cm_away_and_min_depth_blanks_it():
    scan = box_room()
    pose = pose_from_yaw_pitch((0, 2.45, 1.4), math.pi / 2, 0.0)  # wall 5 at y = 2.5
    f = Renderer(scan, K_SMALL, min_depth=0.0).render(pose)
    assert np.all(f.truth == 5)
    assert np.allclose(f.depth, 0.05, atol=1e-4)
    g = Renderer(scan, K_SMALL).render(pose)  # default sensor minimum 0.1 m
    assert np.all(g.depth == 0) and np.all(g.truth == 0)
    assert np.array_equal(g.rgb, f.rgb)  # colour still shows the wall
    assert not np.all(g.rgb == 255)


def test_background_colour_is_configurable():
    scan = box_room()
    up = pose_from_yaw_pitch((0, 0, 1.4), math.pi / 2, math.radians(80))  # no ceiling: sky
    f = Renderer(scan, K_SMALL, background=(10, 20, 30)).render(up)
    sky = f.depth == 0
    assert sky.mean() > 0.3
    assert np.all(f.rgb[sky] == (10, 20, 30))


def test_every_render_starts_from_cleared_targets():
    """Sky after a view full of walls: depth and ids there are 0 again (the id target is integer)."""
    scan = box_room()
    r = Renderer(scan, K_SMALL)
    walls = r.render(_poses()[0])
    assert (walls.truth > 0).mean() > 0.5
    up = r.render(pose_from_yaw_pitch((0, 0, 1.4), math.pi / 2, math.radians(80)))
    sky = up.depth == 0
    assert sky.mean() > 0.3 and np.all(up.truth[sky] == 0)
    assert np.array_equal(r.render(_poses()[0]).truth, walls.truth)


def test_max_depth_clips_far_surfaces():
    scan = box_room()
    f = Renderer(scan, K_SMALL, max_depth=1.0).render(_poses()[0])
    assert f.depth.max() <= 1.0


def _textured_quad(texture: np.ndarray | None = None) -> Scan:
    # A 2 m x 2 m quad at y = 2 facing the camera at the origin (looking +y).
    v = np.array([[-1, 2, 0], [1, 2, 0], [1, 2, 2], [-1, 2, 2]], np.float32)
    faces = np.array([[0, 1, 2], [0, 2, 3]], np.int32)
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32)[faces]
    if texture is None:
        texture = np.zeros((2, 2, 3), np.uint8)
        texture[0, 0] = (255, 0, 0)  # top-left of the image
        texture[0, 1] = (0, 255, 0)
        texture[1, 0] = (0, 0, 255)
        texture[1, 1] = (255, 255, 0)
    mesh = Mesh(v, faces, None, np.full(4, 3, np.int32), uv, texture, source="quad.obj")
    return Scan("quad", "quad", mesh, {3: ObjectInstance(3, "picture", "picture", v)})


def test_texture_path_uses_obj_v_up():
    scan = _textured_quad(np.kron(np.array([[[255, 0, 0], [0, 255, 0]], [[0, 0, 255], [255, 255, 0]]], np.uint8), np.ones((8, 8, 1), np.uint8)))
    k = Intrinsics(96, 96, 40.0, 40.0, 47.5, 47.5)
    pose = pose_from_yaw_pitch((0, 0, 1.0), math.pi / 2, 0.0)
    f = Renderer(scan, k).render(pose)
    assert np.all(f.truth[30:66, 30:66] == 3)
    # Image top-left quadrant of the quad shows the texture's top-left texel.
    assert tuple(f.rgb[36, 36]) == (255, 0, 0)
    assert tuple(f.rgb[36, 60]) == (0, 255, 0)
    assert tuple(f.rgb[60, 36]) == (0, 0, 255)
    assert tuple(f.rgb[60, 60]) == (255, 255, 0)


def test_bad_texture_and_mesh_errors_name_the_source():
    with pytest.raises(ValueError, match="quad.obj"):
        Renderer(_textured_quad(np.zeros((0, 4, 3), np.uint8)), K_SMALL)
    v = np.zeros((3, 3), np.float32)
    with pytest.raises(ValueError, match="no faces.*empty.obj"):
        Mesh(v, np.zeros((0, 3), np.int32), np.zeros((3, 3), np.uint8), source="empty.obj")
    with pytest.raises(ValueError, match="texture"):
        Mesh(v, np.array([[0, 1, 2]]), None, None, np.zeros((1, 3, 2)), None, source="t.obj")


def test_bad_poses_raise():
    r = Renderer(box_room(), K_SMALL)
    with pytest.raises(PoseError, match="non-finite"):
        r.render(np.full((4, 4), np.nan))
    m = np.eye(4)
    m[0, 0] = 2.0
    with pytest.raises(PoseError, match="orthonormal"):
        r.render(m)


def test_render_batch_numbers_frames():
    r = Renderer(box_room(), K_SMALL)
    frames = r.render_batch(_poses()[:3])
    assert [f.frame_id for f in frames] == [0, 1, 2]
    v, f, _ = box_mesh((0, 0, 0), (1, 1, 1), subdiv=2)
    assert len(f) == 6 * 2 * 4 and len(v) == 6 * 9


def test_frustum_culling_changes_nothing(monkeypatch):
    from cgb.render.testing import box_room as room

    scan = room(subdiv=6)
    r = Renderer(scan, K_SMALL)
    culled = [r.render(p) for p in _poses()]
    assert any(sum(n for _, n in r._visible_ranges(p)) < r.n_faces for p in _poses())
    monkeypatch.setattr(r, "_visible_ranges", lambda pose: [(0, r.n_faces)])
    for p, f in zip(_poses(), culled, strict=True):
        g = r.render(p)
        assert np.array_equal(f.truth, g.truth) and np.array_equal(f.depth, g.depth)
        assert np.array_equal(f.rgb, g.rgb)


def test_textured_room_matches_vertex_coloured_geometry():
    scan = box_room(subdiv=4)
    m = scan.mesh
    tex = np.zeros((4, 4, 3), np.uint8)
    tex[..., 1] = 200
    uv = np.full((len(m.faces), 3, 2), 0.5, np.float32)
    textured = Scan("tex", "tex", Mesh(m.vertices, m.faces, None, m.vertex_object_ids, uv, tex, source="t.obj"),
                    scan.objects)
    a, b = Renderer(scan, K_SMALL), Renderer(textured, K_SMALL)
    for p in _poses():
        fa, fb = a.render(p), b.render(p)
        assert np.array_equal(fa.truth, fb.truth)
        assert np.allclose(fa.depth, fb.depth, atol=1e-5)
        assert np.all(fb.rgb[fb.depth > 0] == (0, 200, 0))
