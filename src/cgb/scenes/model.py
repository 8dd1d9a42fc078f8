"""The scene model: meshes, object instances, scans and a scene's history of scans.

Everything here is in the *standardized scene frame* T_s of the scene's
reference scan (z up, metres, walls on the x/y axes, origin at the x/y centre of
the reference scan's bounding box, z = 0 on the floor). Readers convert on load
and keep each scan's ``to_standard`` so that native data (e.g. 3RScan sequence
poses) can be brought into T_s.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from cgb.geometry import Box3D, OrientedBox

#: Labels of room structure: never targets or anchors; they bound free space.
STRUCTURE_LABELS = frozenset({"wall", "floor", "ceiling"})


class ChangeStatus(str, enum.Enum):  # noqa: UP042 (str() stays the member name)
    """How an object changed from a previous scan to a current one."""

    STATIC = "static"
    MOVED = "moved"
    REMOVED = "removed"  # in the previous scan, not in the current one
    ADDED = "added"  # in the current scan, not in the previous one


@dataclass(eq=False)
class Mesh:
    """A triangle mesh with per-vertex colour and/or a UV texture, and instance ids."""

    vertices: np.ndarray
    """(V, 3) float32 positions in T_s, metres."""
    faces: np.ndarray
    """(F, 3) int32 vertex indices, counter-clockwise seen from outside."""
    vertex_colors: np.ndarray | None = None
    """(V, 3) uint8 RGB, or None when the mesh is textured."""
    vertex_object_ids: np.ndarray | None = None
    """(V,) int32 objectId per vertex (0 = unlabelled)."""
    face_uv: np.ndarray | None = None
    """(F, 3, 2) float32 texture coordinates per face corner (OBJ convention: v up)."""
    texture: np.ndarray | None = None
    """(H, W, 3) uint8 RGB texture image for ``face_uv``."""
    source: str = ""
    """File the mesh came from, for error messages."""

    def __post_init__(self) -> None:
        self.vertices = np.ascontiguousarray(self.vertices, dtype=np.float32).reshape(-1, 3)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int32).reshape(-1, 3)
        where = f" ({self.source})" if self.source else ""
        if len(self.faces) == 0:
            raise ValueError(f"mesh has no faces{where}")
        if self.faces.min() < 0 or self.faces.max() >= len(self.vertices):
            raise ValueError(f"mesh face index out of range{where}")
        if self.vertex_colors is not None:
            self.vertex_colors = np.ascontiguousarray(self.vertex_colors, dtype=np.uint8).reshape(-1, 3)
            if len(self.vertex_colors) != len(self.vertices):
                raise ValueError(f"mesh vertex_colors length != vertex count{where}")
        if self.vertex_object_ids is not None:
            self.vertex_object_ids = np.ascontiguousarray(self.vertex_object_ids, dtype=np.int32).reshape(-1)
            if len(self.vertex_object_ids) != len(self.vertices):
                raise ValueError(f"mesh vertex_object_ids length != vertex count{where}")
        if (self.face_uv is None) != (self.texture is None):
            raise ValueError(f"mesh needs both face_uv and texture, or neither{where}")
        if self.face_uv is not None:
            self.face_uv = np.ascontiguousarray(self.face_uv, dtype=np.float32)
            if self.face_uv.shape != (len(self.faces), 3, 2):
                raise ValueError(f"mesh face_uv shape {self.face_uv.shape} != {(len(self.faces), 3, 2)}{where}")
            tex = np.asarray(self.texture)
            if tex.ndim != 3 or tex.shape[2] != 3 or tex.dtype != np.uint8:
                raise ValueError(f"mesh texture must be (H, W, 3) uint8, got {tex.shape} {tex.dtype}{where}")
        if self.vertex_colors is None and self.texture is None:
            raise ValueError(f"mesh has neither vertex colours nor a texture{where}")

    @cached_property
    def face_object_ids(self) -> np.ndarray:
        """(F,) int32 objectId per face: the id most of its three vertices carry."""
        if self.vertex_object_ids is None:
            return np.zeros(len(self.faces), dtype=np.int32)
        ids = self.vertex_object_ids[self.faces]  # (F, 3)
        # Majority of three: if any two agree take it, else the first vertex's id.
        a, b, c = ids[:, 0], ids[:, 1], ids[:, 2]
        return np.where((b == c) & (a != b), b, a).astype(np.int32)

    @property
    def bounds(self) -> Box3D:
        return Box3D.from_points(self.vertices)

    def transformed(self, m: np.ndarray) -> Mesh:
        """A copy with vertices mapped by the 4x4 transform ``m``."""
        v = self.vertices.astype(np.float64) @ m[:3, :3].T + m[:3, 3]
        return Mesh(
            v.astype(np.float32), self.faces, self.vertex_colors, self.vertex_object_ids,
            self.face_uv, self.texture, self.source,
        )


@dataclass(eq=False)
class ObjectInstance:
    """One annotated object of a scan."""

    id: int
    """The scan's objectId (> 0); matched objects keep their id across a scene's scans."""
    label: str
    """Raw label as annotated (3RScan's 528 classes, or the generator's)."""
    category: str
    """Merged category (``cgb.scenes.categories``); ``unknown`` when unmapped."""
    vertices: np.ndarray
    """(N, 3) float32 points of the object in T_s, metres."""
    obb: OrientedBox | None = None
    """Oriented box from the annotation (3RScan's semseg obb), if any, in T_s."""
    front_yaw: float | None = None
    """Facing direction, radians CCW from +x, when known (synthetic scenes)."""
    global_id: int | None = None
    """3RScan's global class id, when known."""
    attributes: dict = field(default_factory=dict)
    """Free-form attributes (3RScan's ``attributes``; the generator's support parent)."""

    def __post_init__(self) -> None:
        self.vertices = np.ascontiguousarray(self.vertices, dtype=np.float32).reshape(-1, 3)

    @cached_property
    def box(self) -> Box3D:
        """Axis-aligned box of the vertices in T_s (the ground-truth box convention)."""
        return Box3D.from_points(self.vertices)

    @property
    def is_structure(self) -> bool:
        return self.category in STRUCTURE_LABELS or self.label in STRUCTURE_LABELS


@dataclass(eq=False)
class Scan:
    """One scan of a scene: a mesh and its objects, in the scene's standardized frame."""

    id: str
    """Scan id (3RScan's UUID-like id, or the generator's)."""
    scene_id: str
    """Id of the scene's reference scan."""
    mesh: Mesh
    """The scan's mesh in T_s."""
    objects: dict[int, ObjectInstance]
    """objectId -> instance."""
    to_standard: np.ndarray = field(default_factory=lambda: np.eye(4))
    """(4, 4) float64 map from the scan's native file coordinates to T_s."""
    path: Path | None = None
    """Folder of the scan on disk, when read from a root."""

    @property
    def is_reference(self) -> bool:
        return self.id == self.scene_id

    @property
    def sequence_dir(self) -> Path | None:
        """``<scan>/sequence`` when present on disk (3RScan's RGB-D frames)."""
        if self.path is None:
            return None
        d = self.path / "sequence"
        return d if d.is_dir() else None

    def non_structure(self) -> dict[int, ObjectInstance]:
        """Objects that may be targets or anchors (no walls, floors, ceilings)."""
        return {i: o for i, o in self.objects.items() if not o.is_structure}

    @cached_property
    def room_bounds(self) -> Box3D:
        """Axis-aligned extent of the whole scan mesh."""
        return self.mesh.bounds


#: Centre shift (metres) above which an object present in two scans counts as moved by geometry.
MOVE_TOLERANCE = 0.05
#: Where a scene's change status comes from: the dataset's annotations, or box geometry.
STATUS_SOURCES = ("annotated", "geometric")
_SAME_POSE = (0.01, math.radians(1.0))  # an annotated motion below 1 cm and 1 degree is no motion


def _is_identity(m: np.ndarray) -> bool:
    c = (np.trace(m[:3, :3]) - 1.0) / 2.0
    return bool(np.linalg.norm(m[:3, 3]) < _SAME_POSE[0] and math.acos(float(np.clip(c, -1, 1))) < _SAME_POSE[1])


@dataclass(eq=False)
class SceneHistory:
    """A scene: its reference scan and the rescans of the same room."""

    reference: Scan
    rescans: list[Scan]
    annotated: dict[str, dict[int, ChangeStatus]] = field(default_factory=dict)
    """Per rescan id: change status of objects relative to the reference as the
    dataset annotates it (3RScan's rigid / nonrigid / removed lists); may be empty."""
    motions: dict[str, dict[int, np.ndarray]] = field(default_factory=dict)
    """Per rescan id: objectId -> (4, 4) float64 transform in T_s taking the object from
    the reference to the rescan, as annotated (3RScan's rigid transforms); may be empty."""
    truth: dict = field(default_factory=dict)
    """What only a generator knows (synthetic scenes): per rescan id, its registration
    error and the objects nudged without an annotation. For diagnostics and tests; never
    for methods. Empty for real data."""
    split: str = ""
    """The scene's ``type`` in 3RScan.json (``train``, ``validation``, ``test``), or ''."""

    @property
    def id(self) -> str:
        return self.reference.id

    @property
    def scans(self) -> list[Scan]:
        return [self.reference, *self.rescans]

    def scan(self, scan_id: str) -> Scan:
        for s in self.scans:
            if s.id == scan_id:
                return s
        raise KeyError(f"scene {self.id}: no scan {scan_id!r}")

    def has_annotations(self, previous: str, current: str) -> bool:
        """True when every rescan of the pair has its annotated changes."""
        return all(s == self.id or s in self.annotated for s in (previous, current))

    def status(self, previous: str, current: str, source: str = "annotated") -> dict[int, ChangeStatus]:
        """Change status of every non-structure object from scan ``previous`` to scan ``current``.

        Present only in ``previous``: removed; only in ``current``: added. For
        objects in both, ``source`` decides: ``annotated`` (the default, as the
        authors' sampler reads 3RScan) takes the dataset's annotations, since
        two reconstructions of a static object never have the same box; a pair
        without annotations (a hand-made scene) falls back to geometry.
        ``geometric``: moved when the box centre moved by more than
        ``MOVE_TOLERANCE`` metres or its size changed by more than that.
        """
        if source not in STATUS_SOURCES:
            raise ValueError(f"unknown change-status source {source!r}; expected one of {STATUS_SOURCES}")
        a, b = self.scan(previous).non_structure(), self.scan(current).non_structure()
        annotated = source == "annotated" and self.has_annotations(previous, current)
        out: dict[int, ChangeStatus] = {}
        for oid in a.keys() | b.keys():
            if oid not in b:
                out[oid] = ChangeStatus.REMOVED
            elif oid not in a:
                out[oid] = ChangeStatus.ADDED
            elif annotated:
                out[oid] = ChangeStatus.MOVED if self._annotated_move(previous, current, oid) else ChangeStatus.STATIC
            else:
                ba, bb = a[oid].box, b[oid].box
                shift = float(np.linalg.norm(ba.center - bb.center))
                resize = float(np.abs(ba.size - bb.size).max())
                moved = shift > MOVE_TOLERANCE or resize > MOVE_TOLERANCE
                out[oid] = ChangeStatus.MOVED if moved else ChangeStatus.STATIC
        return dict(sorted(out.items()))

    def _moved_from_reference(self, scan_id: str, oid: int) -> bool:
        return scan_id != self.id and self.annotated.get(scan_id, {}).get(oid) == ChangeStatus.MOVED

    def _annotated_move(self, previous: str, current: str, oid: int) -> bool:
        mp, mc = self._moved_from_reference(previous, oid), self._moved_from_reference(current, oid)
        if previous == self.id or current == self.id or not (mp and mc):
            return mp or mc
        # Moved in both rescans: the same annotated motion means it stayed between them.
        tp, tc = self.motions.get(previous, {}).get(oid), self.motions.get(current, {}).get(oid)
        return tp is None or tc is None or not _is_identity(tc @ np.linalg.inv(tp))

    def status_disagreements(self, previous: str, current: str) -> list[tuple[int, ChangeStatus, ChangeStatus]]:
        """(objectId, annotated, geometric) for every object whose two statuses differ."""
        if not self.has_annotations(previous, current):
            return []
        ann, geo = self.status(previous, current), self.status(previous, current, "geometric")
        return [(oid, ann[oid], geo[oid]) for oid in ann if ann[oid] != geo[oid]]
