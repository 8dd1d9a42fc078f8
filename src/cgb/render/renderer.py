"""Rasterise a scan's mesh into RGB, z-depth and instance ids in one pass.

The projection is built straight from the OpenCV intrinsics, not from a GL
field of view: a camera point (x, y, z) lands at pixel u = fx x / z + cx,
v = fy y / z + cy, with integer (u, v) at pixel centres. GL samples a pixel at
its centre, window coordinate i + 0.5, so the shader adds half a pixel to the
principal point. Window row v is image row v (no vertical flip): the read-back
buffer is already in image order.

Outputs per pixel (no multisampling, so depth and ids are never blended):
colour, linear depth z = 1 / gl_FragCoord.w (exactly the camera z, since
w_clip = z), and the object id of the visible face. Faces are drawn unindexed
(three vertices of their own each), so the face's object id rides on its
vertices as a ``flat`` attribute: a per-fragment lookup of the id in a face
texture (``gl_PrimitiveID``) made llvmpipe about five times slower. Faces are
grouped into 1 m chunks at upload and chunks outside the view frustum are not
drawn, which roughly halves the geometry work of a room seen from inside.
Depth goes to an R32F target and ids to an R32I one (they ride on the
vertices as floats, exact up to 2**24): each is read straight into the array
the frame keeps, with no copy or conversion after (a shared RG32F target cost
two whole-image passes per render to split and convert).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import moderngl
import numpy as np

from cgb import limits
from cgb.frame import Frame
from cgb.geometry import Intrinsics, Pose, PoseError
from cgb.render.context import get_context, gl_lock
from cgb.render.lazy import render_lazy
from cgb.scenes.model import Scan

#: Near clipping plane in metres: small enough that a camera 5 cm from a wall sees it.
NEAR_PLANE = 0.01
#: Edge of the grid cells that group faces into chunks for frustum culling, metres.
_CHUNK = 1.0

_VERTEX_SHADER = """
#version 330
uniform mat4 world_to_cam;
uniform vec4 intr;   // fx, fy, cx + 0.5, cy + 0.5
uniform vec2 size;   // width, height in pixels
uniform vec2 zmap;   // clip z = zmap.x * z + zmap.y
in vec3 in_pos;
in float in_id;
flat out float v_id;
#ifdef TEXTURED
in vec2 in_uv;
out vec2 v_uv;
#else
in vec3 in_color;
out vec3 v_color;
#endif
void main() {
    vec4 pc = world_to_cam * vec4(in_pos, 1.0);
    float z = pc.z;
    // NDC x = 2 (u + 0.5) / W - 1 with u = fx x / z + cx, multiplied through by w = z.
    float xc = 2.0 * (intr.x * pc.x + intr.z * z) / size.x - z;
    float yc = 2.0 * (intr.y * pc.y + intr.w * z) / size.y - z;
    gl_Position = vec4(xc, yc, zmap.x * z + zmap.y, z);
    v_id = in_id;
#ifdef TEXTURED
    v_uv = in_uv;
#else
    v_color = in_color;
#endif
}
"""

_FRAGMENT_SHADER = """
#version 330
uniform float min_depth;
flat in float v_id;
#ifdef TEXTURED
uniform sampler2D tex;
in vec2 v_uv;
#else
in vec3 v_color;
#endif
layout(location = 0) out vec4 out_color;
layout(location = 1) out float out_depth;
layout(location = 2) out int out_id;
void main() {
#ifdef TEXTURED
    out_color = vec4(texture(tex, vec2(v_uv.x, 1.0 - v_uv.y)).rgb, 1.0);  // OBJ: v up
#else
    out_color = vec4(v_color, 1.0);
#endif
    float z = 1.0 / gl_FragCoord.w;
    float oid = v_id;
    // Nearer than the sensor's minimum range: the colour camera still sees it, depth does not.
    bool blind = z < min_depth;
    out_depth = blind ? 0.0 : z;
    out_id = blind ? 0 : int(oid);
}
"""


def _chunk_faces(vertices: np.ndarray, faces: np.ndarray, size: float = _CHUNK):
    """Order faces by the ``size``-metre grid cell of their centroid, for frustum culling.

    Returns the face order and per chunk (first face, face count, (C, 8, 3) box corners).
    """
    tri = vertices[faces]  # (F, 3, 3)
    cell = np.floor(tri.mean(axis=1) / size).astype(np.int64)
    cell -= cell.min(axis=0)
    dims = cell.max(axis=0) + 1
    key = (cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]
    order = np.argsort(key, kind="stable")
    key = key[order]
    starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    counts = np.diff(np.r_[starts, len(key)])
    t = tri[order]
    lo = np.minimum.reduceat(t.min(axis=1), starts, axis=0)
    hi = np.maximum.reduceat(t.max(axis=1), starts, axis=0)
    sel = np.array([[(i >> b) & 1 for b in range(3)] for i in range(8)], bool)  # (8, 3) corner pattern
    corners = np.where(sel[None], hi[:, None], lo[:, None]).astype(np.float64)
    return order, (starts, counts, corners)


def _as_pose(pose: Pose | np.ndarray) -> Pose:
    if isinstance(pose, Pose):
        return pose
    try:
        return Pose.from_matrix(pose)
    except PoseError as exc:
        raise PoseError(f"Renderer.render: bad pose: {exc}") from exc


class Renderer:
    """Renders one scan from many poses; the mesh is uploaded once.

    ``background``: RGB shown where no surface is hit. ``min_depth``: sensor
    minimum range in metres; nearer pixels get depth 0 and id 0 (their colour
    is kept). ``max_depth``: far clipping plane in metres.
    """

    def __init__(
        self,
        scan: Scan,
        intrinsics: Intrinsics,
        *,
        background: Sequence[int] = (255, 255, 255),
        min_depth: float = 0.1,
        max_depth: float = 20.0,
    ) -> None:
        if not (0 <= min_depth < max_depth) or max_depth <= NEAR_PLANE:
            raise ValueError(f"Renderer: need 0 <= min_depth < max_depth, got {min_depth}, {max_depth}")
        if len(background) != 3:
            raise ValueError(f"Renderer: background must be 3 values (RGB), got {background!r}")
        self.scan = scan
        self.intrinsics = intrinsics
        self.background = tuple(int(c) for c in background)
        self.min_depth = float(min_depth)
        self.max_depth = float(max_depth)
        self.ctx = get_context()
        self._resources: list = []
        with gl_lock, self.ctx:
            self._upload(scan)
            self._make_targets()

    # -- set-up -------------------------------------------------------------
    def _keep(self, obj):
        self._resources.append(obj)
        return obj

    def _upload(self, scan: Scan) -> None:
        mesh, ctx = scan.mesh, self.ctx
        where = mesh.source or f"scan {scan.id}"
        textured = mesh.texture is not None
        defines = "#define TEXTURED\n" if textured else ""
        head = "#version 330\n" + defines
        prog = self._keep(ctx.program(
            vertex_shader=head + _VERTEX_SHADER.replace("#version 330\n", "", 1),
            fragment_shader=head + _FRAGMENT_SHADER.replace("#version 330\n", "", 1),
        ))
        self.prog = prog
        n_faces = len(mesh.faces)
        order, self._chunks = _chunk_faces(mesh.vertices, mesh.faces)
        faces = mesh.faces[order]
        ids = np.asarray(mesh.face_object_ids, dtype=np.float64)[order]
        if ids.max(initial=0) >= 2**24:
            raise ValueError(f"Renderer: object ids of {where} exceed 2**24")
        # Every (sorted) face has three vertices of its own: face i is vertices 3i..3i+2.
        pos = np.ascontiguousarray(mesh.vertices[faces.reshape(-1)], dtype=np.float32)
        vbo = self._keep(ctx.buffer(pos.tobytes()))
        idb = self._keep(ctx.buffer(np.repeat(ids.astype(np.float32), 3).tobytes()))
        if textured:
            tex = np.asarray(mesh.texture)
            if tex.ndim != 3 or tex.shape[2] not in (3, 4) or tex.shape[0] == 0 or tex.shape[1] == 0:
                raise ValueError(f"Renderer: texture of {where} has shape {tex.shape}, need (H, W, 3)")
            uv = np.asarray(mesh.face_uv, dtype=np.float32)
            if uv.shape != (n_faces, 3, 2):
                raise ValueError(f"Renderer: face_uv of {where} has shape {uv.shape}, need ({n_faces}, 3, 2)")
            uv = uv[order]
            uvb = self._keep(ctx.buffer(np.ascontiguousarray(uv.reshape(-1, 2)).tobytes()))
            self.vao = self._keep(ctx.vertex_array(
                prog, [(vbo, "3f", "in_pos"), (uvb, "2f", "in_uv"), (idb, "1f", "in_id")]))
            data = np.ascontiguousarray(tex[..., :3], dtype=np.uint8).tobytes()
            t = self._keep(ctx.texture((tex.shape[1], tex.shape[0]), 3, data, alignment=1))
            t.build_mipmaps()
            t.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
            t.repeat_x = t.repeat_y = True
            t.use(location=1)
            self._tex = t
            prog["tex"].value = 1
        else:
            colors = np.ascontiguousarray(np.asarray(mesh.vertex_colors, dtype=np.uint8)[faces.reshape(-1)])
            cbo = self._keep(ctx.buffer(colors.tobytes()))
            self.vao = self._keep(ctx.vertex_array(
                prog, [(vbo, "3f", "in_pos"), (cbo, "3f1", "in_color"), (idb, "1f", "in_id")]))
            self._tex = None
        self.n_faces = n_faces

    def _make_targets(self) -> None:
        k, ctx = self.intrinsics, self.ctx
        size = (k.width, k.height)
        self._color = self._keep(ctx.renderbuffer(size, 4))
        self._depth = self._keep(ctx.renderbuffer(size, 1, dtype="f4"))
        self._ids = self._keep(ctx.renderbuffer(size, 1, dtype="i4"))  # cleared as integers by moderngl
        self._zbuf = self._keep(ctx.depth_renderbuffer(size))
        self.fbo = self._keep(ctx.framebuffer([self._color, self._depth, self._ids], self._zbuf))
        # A colour-only framebuffer over the same attachment, so that colour can
        # be cleared to the background while depth/id clear to 0 (one glClear
        # colour applies to all targets).
        self._fbo_color = self._keep(ctx.framebuffer([self._color]))
        n, f = NEAR_PLANE, self.max_depth
        p = self.prog
        p["intr"].value = (k.fx, k.fy, k.cx + 0.5, k.cy + 0.5)
        p["size"].value = (float(k.width), float(k.height))
        p["zmap"].value = ((f + n) / (f - n), -2.0 * f * n / (f - n))
        p["min_depth"].value = self.min_depth
        self._bg = tuple(c / 255.0 for c in self.background)

    # -- rendering --------------------------------------------------------
    def render(self, pose: Pose | np.ndarray, frame_id: int = -1) -> Frame:
        """One frame from camera-to-world ``pose`` (a ``Pose`` or a 4x4 matrix)."""
        limits.check("rendering")
        pose = _as_pose(pose)
        # One thread at a time may hold the context; make it current for this
        # call only (another GL library or thread may use its own in between).
        with gl_lock, self.ctx:
            return self._render(pose, frame_id)

    def _render(self, pose: Pose, frame_id: int) -> Frame:
        k, ctx = self.intrinsics, self.ctx
        w2c = pose.inverse().matrix.astype(np.float32)
        self.prog["world_to_cam"].write(np.ascontiguousarray(w2c.T).tobytes())  # GL is column-major
        # Main clear: depth and id targets to 0 (no hit) and z-buffer to far; then the
        # colour-only framebuffer to the background colour.
        self.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        self._fbo_color.clear(*self._bg, 1.0)
        self.fbo.use()
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.disable(moderngl.CULL_FACE)
        if self._tex is not None:
            self._tex.use(location=1)
        for first, count in self._visible_ranges(pose):
            self.vao.render(moderngl.TRIANGLES, vertices=3 * count, first=3 * first)
        h, w = k.height, k.width
        # Read into fresh arrays: the frame owns them.
        rgb = np.empty((h, w, 3), np.uint8)
        self.fbo.read_into(rgb, components=3, attachment=0)
        depth = np.empty((h, w), np.float32)
        self.fbo.read_into(depth, components=1, attachment=1, dtype="f4")
        truth = np.empty((h, w), np.int32)
        self.fbo.read_into(truth, components=1, attachment=2, dtype="i4")
        return Frame(rgb, depth, pose, k, truth, frame_id, self.scan.id)

    def _visible_ranges(self, pose: Pose) -> list[tuple[int, int]]:
        """(first face, face count) runs of chunks whose box meets the view frustum."""
        k = self.intrinsics
        first, count, corners = self._chunks
        r, t = pose.rotation, pose.position
        c = (corners - t) @ r  # (C, 8, 3) in camera axes
        x, y, z = c[..., 0], c[..., 1], c[..., 2]
        # Half-spaces through the camera centre bounding the image, plus near and far.
        outside = [
            z < NEAR_PLANE, z > self.max_depth,
            k.fx * x + (k.cx + 0.5) * z < 0, k.fx * x + (k.cx + 0.5 - k.width) * z > 0,
            k.fy * y + (k.cy + 0.5) * z < 0, k.fy * y + (k.cy + 0.5 - k.height) * z > 0,
        ]
        culled = np.zeros(len(first), bool)
        for o in outside:
            culled |= o.all(axis=1)
        runs: list[tuple[int, int]] = []
        for f, n in zip(first[~culled].tolist(), count[~culled].tolist(), strict=True):
            if runs and runs[-1][0] + runs[-1][1] == f:  # merge adjacent chunks into one draw
                runs[-1] = (runs[-1][0], runs[-1][1] + n)
            else:
                runs.append((f, n))
        return runs

    def render_lazy(self, pose: Pose | np.ndarray, frame_id: int = -1) -> Frame:
        """``render``, kept as a view whose pixels may be dropped and drawn again (``cgb.render.lazy``)."""
        return render_lazy(self, _as_pose(pose), frame_id)

    @property
    def released(self) -> bool:
        """True once ``release`` freed the GL objects (it cannot render any more)."""
        return not self._resources

    def render_batch(self, poses: Iterable[Pose | np.ndarray]) -> list[Frame]:
        """``render`` for each pose; frame ids are the positions in ``poses``."""
        return [self.render(p, i) for i, p in enumerate(poses)]

    # -- lifetime -----------------------------------------------------------
    def release(self) -> None:
        """Free the GL objects now (they are also freed with the context)."""
        with gl_lock, self.ctx:
            for obj in reversed(self._resources):
                try:
                    obj.release()
                except Exception:  # already gone with its context
                    pass
            self._resources.clear()

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc) -> None:
        self.release()
