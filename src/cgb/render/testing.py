"""Box rooms for tests and benchmarks: a floor, four walls and furniture boxes.

Small, dependency-free scenes with exact geometry, so renderers, trajectories
and memory stores can be checked against closed-form answers. Faces are
shaded by orientation (top brighter than sides) so that a picture of the
room reads as 3D.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cgb.scenes.model import Mesh, ObjectInstance, Scan

# Six faces of the unit cube [0, 1]^3: (origin corner, edge u, edge v), outward normal u x v.
_FACES = [
    ((0, 0, 0), (0, 1, 0), (1, 0, 0)),  # bottom (-z)
    ((0, 0, 1), (1, 0, 0), (0, 1, 0)),  # top (+z)
    ((0, 0, 0), (1, 0, 0), (0, 0, 1)),  # -y
    ((0, 1, 0), (0, 0, 1), (1, 0, 0)),  # +y
    ((0, 0, 0), (0, 0, 1), (0, 1, 0)),  # -x
    ((1, 0, 0), (0, 1, 0), (0, 0, 1)),  # +x
]
_SHADE = [0.55, 1.0, 0.8, 0.85, 0.7, 0.75]


@dataclass(frozen=True)
class BoxSpec:
    """One axis-aligned box object of a test room."""

    oid: int
    """objectId (> 0)."""
    label: str
    """Label, e.g. ``table``; ``wall``/``floor`` mark room structure."""
    lo: tuple[float, float, float]
    """Minimum corner, metres."""
    hi: tuple[float, float, float]
    """Maximum corner, metres."""
    color: tuple[int, int, int]
    """Base RGB colour."""


def box_mesh(lo: Sequence[float], hi: Sequence[float], subdiv: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closed box surface: (V, 3) float32 vertices, (F, 3) int32 faces, (F,) face index 0..5.

    Each side is a ``subdiv`` x ``subdiv`` grid of quads (2 * subdiv**2 triangles),
    wound counter-clockwise seen from outside.
    """
    lo_a, hi_a = np.asarray(lo, float), np.asarray(hi, float)
    ext = hi_a - lo_a
    t = np.linspace(0.0, 1.0, subdiv + 1)
    gu, gv = np.meshgrid(t, t, indexing="ij")
    verts, faces, side = [], [], []
    n = 0
    for k, (o, u, v) in enumerate(_FACES):
        p = np.asarray(o, float) + gu[..., None] * np.asarray(u, float) + gv[..., None] * np.asarray(v, float)
        verts.append((lo_a + p * ext).reshape(-1, 3))
        idx = np.arange((subdiv + 1) ** 2).reshape(subdiv + 1, subdiv + 1) + n
        a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
        quads = np.stack([a, b, c, a, c, d], axis=-1).reshape(-1, 3)
        faces.append(quads)
        side.append(np.full(len(quads), k))
        n += (subdiv + 1) ** 2
    return (np.concatenate(verts).astype(np.float32), np.concatenate(faces).astype(np.int32),
            np.concatenate(side))


def default_boxes(width: float = 4.0, depth: float = 5.0, height: float = 2.6) -> list[BoxSpec]:
    """A furnished ``width`` x ``depth`` room centred on the origin, floor at z = 0."""
    hx, hy, t = width / 2, depth / 2, 0.1
    out = [
        BoxSpec(1, "floor", (-hx - t, -hy - t, -t), (hx + t, hy + t, 0.0), (150, 120, 90)),
        BoxSpec(2, "wall", (-hx - t, -hy - t, 0.0), (-hx, hy + t, height), (225, 220, 205)),
        BoxSpec(3, "wall", (hx, -hy - t, 0.0), (hx + t, hy + t, height), (215, 220, 225)),
        BoxSpec(4, "wall", (-hx, -hy - t, 0.0), (hx, -hy, height), (230, 215, 200)),
        BoxSpec(5, "wall", (-hx, hy, 0.0), (hx, hy + t, height), (200, 215, 230)),
    ]
    # Furniture in room coordinates relative to the half extents (fits 3x3 m and up).
    out += [
        BoxSpec(10, "table", (0.3, 0.8, 0.0), (1.3, 1.6, 0.75), (120, 70, 30)),
        BoxSpec(11, "chair", (-0.3, 0.9, 0.0), (0.15, 1.35, 0.9), (200, 40, 40)),
        BoxSpec(12, "cabinet", (-hx, -hy + 0.5, 0.0), (-hx + 0.45, -hy + 1.5, 1.1), (60, 110, 170)),
        BoxSpec(13, "bed", (hx - 1.4, -hy, 0.0), (hx, -hy + 2.0, 0.5), (90, 160, 90)),
        BoxSpec(14, "lamp", (0.6, 1.0, 0.75), (0.8, 1.2, 1.15), (240, 200, 40)),
        BoxSpec(15, "box", (-hx + 0.05, -hy + 0.7, 1.1), (-hx + 0.4, -hy + 1.0, 1.35), (170, 60, 160)),
    ]
    return out


def box_room(
    boxes: Sequence[BoxSpec] | None = None,
    *,
    scan_id: str = "room-0",
    subdiv: int = 1,
    ceiling: float | None = None,
) -> Scan:
    """A ``Scan`` made of ``boxes`` (default: ``default_boxes()``).

    ``subdiv`` splits each box side into a grid (12 * subdiv**2 triangles per
    box), to make large meshes for benchmarks. ``ceiling`` adds a ceiling slab
    at that height (metres).
    """
    specs = list(default_boxes() if boxes is None else boxes)
    if ceiling is not None:
        lo = np.min([b.lo for b in specs], axis=0)
        hi = np.max([b.hi for b in specs], axis=0)
        specs.append(BoxSpec(max(b.oid for b in specs) + 1, "ceiling", (lo[0], lo[1], ceiling),
                             (hi[0], hi[1], ceiling + 0.1), (245, 245, 245)))
    verts, faces, colors, vids = [], [], [], []
    objects: dict[int, ObjectInstance] = {}
    n = 0
    for b in specs:
        v, f, side = box_mesh(b.lo, b.hi, subdiv)
        # Colour per vertex; shading varies per side, and sides do not share vertices.
        per_side_v = np.repeat(np.arange(6), (subdiv + 1) ** 2)
        shade = np.asarray(_SHADE)[per_side_v][:, None]
        colors.append(np.clip(np.asarray(b.color, float) * shade, 0, 255).astype(np.uint8))
        verts.append(v)
        faces.append(f + n)
        vids.append(np.full(len(v), b.oid, dtype=np.int32))
        n += len(v)
        cat = b.label
        objects[b.oid] = ObjectInstance(b.oid, b.label, cat, v)
    mesh = Mesh(np.concatenate(verts), np.concatenate(faces), np.concatenate(colors),
                np.concatenate(vids), source=f"box_room:{scan_id}")
    return Scan(scan_id, scan_id, mesh, objects)
