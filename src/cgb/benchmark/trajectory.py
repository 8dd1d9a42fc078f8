"""Handheld-scan camera trajectories through a scan's free space.

A person scanning a room walks a loop 0.6-1.0 m from the walls, around the
furniture, sweeping the camera between the room's interior and the walls and
tilting it down a little. We plan that on an occupancy grid of the scan:

1. Rasterise the mesh onto a 5 cm x-y grid by sampling points on its
   triangles. Floor triangles give the room's interior, wall triangles bound
   it, and the footprints (holes filled) of every other object between
   3 cm and 1.9 m above the floor are obstacles (rugs and ceiling lamps are not).
2. Free cells: inside the room, >= 0.6 m from walls and >= 0.3 m from obstacles.
3. Waypoints on the ring 0.6-1.0 m from the walls, one per 5 degrees around the
   room centre, joined by shortest grid paths through free cells; the loop is
   smoothed and walked at 1 cm steps.
4. Heading sweeps sinusoidally +-100 degrees about the direction to the room centre,
   pitch between -30 and -5 degrees, height 1.3-1.6 m; phases and periods are drawn
   from the seed. A frame is kept whenever travel / spacing + turn / turn_deg
   since the last kept frame reaches 1.

Real 3RScan scans use their own recorded poses (``sequence_trajectory``).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from cgb.geometry import Pose, pose_from_yaw_pitch
from cgb.scenes.model import Scan
from cgb.scenes.rscan.sequence import read_sequence

CELL = 0.05
"""Occupancy grid cell size, metres."""
WALL_CLEARANCE = (0.6, 1.0)
"""Ring of camera distances from the walls, metres."""
OBSTACLE_CLEARANCE = 0.3
"""Minimum camera distance from furniture footprints, metres."""
HEIGHT_RANGE = (1.3, 1.6)
"""Camera heights above the floor, metres (within the 1.2-1.7 m of a handheld scan)."""
PITCH_RANGE_DEG = (-30.0, -5.0)
"""Camera pitch range, degrees (negative looks down)."""
SWEEP_DEG = 100.0
"""Amplitude of the heading sweep about the direction to the room centre, degrees."""


class OccupancyGrid:
    """Room interior, walls and obstacles of a scan on an x-y grid (``CELL`` metres)."""

    def __init__(self, scan: Scan, cell: float = CELL, seed: int = 0) -> None:
        self.scan, self.cell = scan, cell
        mesh = scan.mesh
        lo, hi = mesh.vertices.min(0), mesh.vertices.max(0)
        self.origin = lo[:2] - 2 * cell
        self.shape = tuple(int(n) for n in np.ceil((hi[:2] - self.origin) / cell).astype(int) + 3)
        self.floor_z = 0.0  # T_s convention: z = 0 on the floor
        rng = np.random.default_rng(seed)
        fid = mesh.face_object_ids
        labels = {oid: (o.label, o.is_structure) for oid, o in scan.objects.items()}
        floor_ids = [i for i, (lab, _) in labels.items() if lab == "floor"]
        wall_ids = [i for i, (lab, s) in labels.items() if s and lab not in ("floor", "ceiling")]
        # Walls where a person walks (not the ceiling, not a floor seam).
        walls = self._raster(self._sample(np.isin(fid, wall_ids), rng, zmin=0.1, zmax=2.0))
        if floor_ids:
            floor = self._raster(self._sample(np.isin(fid, floor_ids), rng))
            floor = ndimage.binary_closing(floor, iterations=2)
        else:  # no floor annotation: whatever the walls enclose
            floor = walls.copy()
        self.interior = ndimage.binary_fill_holes(floor | walls) & ~walls
        if not floor_ids:
            self.interior &= ~ndimage.binary_dilation(walls, iterations=1)
        self.obstacles = np.zeros(self.shape, bool)
        for oid, (_, structure) in labels.items():
            if structure:
                continue
            pts = self._sample(fid == oid, rng, zmin=self.floor_z + 0.03, zmax=self.floor_z + 1.9)
            if len(pts):
                self.obstacles |= ndimage.binary_fill_holes(ndimage.binary_closing(self._raster(pts), iterations=1)
                                                            | self._raster(pts))
        self.wall_distance = ndimage.distance_transform_edt(self.interior) * cell
        self.obstacle_distance = ndimage.distance_transform_edt(~self.obstacles) * cell

    def _sample(self, face_mask: np.ndarray, rng: np.random.Generator, zmin: float = -np.inf,
                zmax: float = np.inf) -> np.ndarray:
        """(N, 3) points on the selected triangles, about 4 per cell of area, within [zmin, zmax]."""
        mesh = self.scan.mesh
        tri = mesh.vertices[mesh.faces[face_mask]].astype(np.float64)  # (T, 3, 3)
        if len(tri) == 0:
            return np.zeros((0, 3))
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        n = np.minimum(np.ceil(area / (self.cell**2 / 4)).astype(int), 200_000)
        rep = np.repeat(np.arange(len(tri)), n)
        a, b = rng.random(len(rep)), rng.random(len(rep))
        flip = a + b > 1
        a[flip], b[flip] = 1 - a[flip], 1 - b[flip]
        t = tri[rep]
        pts = t[:, 0] + a[:, None] * (t[:, 1] - t[:, 0]) + b[:, None] * (t[:, 2] - t[:, 0])
        pts = np.concatenate([pts, tri.reshape(-1, 3)])
        return pts[(pts[:, 2] >= zmin) & (pts[:, 2] <= zmax)]

    def _raster(self, pts: np.ndarray) -> np.ndarray:
        m = np.zeros(self.shape, bool)
        if len(pts):
            ij = self.to_cell(pts[:, :2])
            m[ij[:, 0], ij[:, 1]] = True
        return m

    def to_cell(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) int cell indices of (N, 2) x-y positions (clipped to the grid)."""
        ij = np.floor((np.asarray(xy, float) - self.origin) / self.cell).astype(int)
        return np.clip(ij, 0, np.array(self.shape) - 1)

    def to_xy(self, ij: np.ndarray) -> np.ndarray:
        """(N, 2) cell centres in metres."""
        return self.origin + (np.asarray(ij, float) + 0.5) * self.cell

    def free(self, wall: float, obstacle: float) -> np.ndarray:
        """Cells inside the room at least ``wall`` m from walls and ``obstacle`` m from furniture."""
        return self.interior & (self.wall_distance >= wall) & (self.obstacle_distance >= obstacle)


def _grid_graph(free: np.ndarray, cell: float):
    idx = -np.ones(free.shape, int)
    cells = np.argwhere(free)
    idx[free] = np.arange(len(cells))
    rows, cols, w = [], [], []
    h, wd = free.shape
    for di, dj in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = idx[: h - di, max(0, -dj): wd - max(0, dj)]
        b = idx[di:, max(0, dj): wd - max(0, -dj)]
        ok = (a >= 0) & (b >= 0)
        rows.append(a[ok])
        cols.append(b[ok])
        w.append(np.full(ok.sum(), cell * math.hypot(di, dj)))
    r, c, ww = np.concatenate(rows), np.concatenate(cols), np.concatenate(w)
    g = coo_matrix((np.concatenate([ww, ww]), (np.concatenate([r, c]), np.concatenate([c, r]))),
                   shape=(len(cells), len(cells))).tocsr()
    return g, idx, cells


def _loop_path(grid: OccupancyGrid, rng: np.random.Generator) -> np.ndarray:
    """(N, 2) x-y points of a closed walk around the room through free cells."""
    for wall_min, obs_min in ((WALL_CLEARANCE[0], OBSTACLE_CLEARANCE), (0.45, 0.25), (0.3, 0.15), (0.2, 0.1)):
        free = grid.free(wall_min, obs_min)
        lab, n = ndimage.label(free, structure=np.ones((3, 3)))
        if n == 0:
            continue
        free = lab == (1 + int(np.argmax(ndimage.sum(free, lab, range(1, n + 1)))))
        if free.sum() >= 8:
            break
    else:
        raise ValueError(f"scan {grid.scan.id}: no free floor space for a scanning trajectory")
    ring_hi = max(WALL_CLEARANCE[1], wall_min + 0.4)
    ring = free & (grid.wall_distance <= ring_hi)
    if ring.sum() < 8:
        ring = free
    cells = np.argwhere(ring)
    xy = grid.to_xy(cells)
    centre = grid.to_xy(np.argwhere(free)).mean(0)
    ang = np.arctan2(xy[:, 1] - centre[1], xy[:, 0] - centre[0])
    bins = np.floor((ang + math.pi) / math.radians(5)).astype(int)
    target = 0.5 * (wall_min + ring_hi)
    score = np.abs(grid.wall_distance[cells[:, 0], cells[:, 1]] - target) + 1e-3 * rng.random(len(cells))
    way = []
    for b in np.unique(bins):
        sel = np.flatnonzero(bins == b)
        way.append(cells[sel[np.argmin(score[sel])]])
    way = np.array(way)
    graph, idx, all_cells = _grid_graph(free, grid.cell)
    nodes = idx[way[:, 0], way[:, 1]]
    start = int(rng.integers(len(nodes)))
    nodes = np.roll(nodes, -start)
    if rng.random() < 0.5:
        nodes = nodes[::-1]
    dist, pred = dijkstra(graph, indices=nodes, return_predecessors=True)
    path = [nodes[0]]
    cur = 0
    order = list(range(1, len(nodes))) + [0]
    for nxt in order:
        tgt = nodes[nxt]
        if not np.isfinite(dist[cur, tgt]):
            continue  # unreachable within the limit: skip this waypoint
        seg, k = [], tgt
        while k != nodes[cur]:
            seg.append(k)
            k = pred[cur, k]
        path.extend(seg[::-1])
        cur = nxt
    pts = grid.to_xy(all_cells[np.array(path)])
    if len(pts) < 2:
        raise ValueError(f"scan {grid.scan.id}: free floor space too small for a scanning trajectory")
    # Smooth cyclically (window ~0.35 m); keep the raw point where smoothing leaves free space.
    k = 7
    ext = np.concatenate([pts[-k:], pts, pts[:k]])
    kernel = np.ones(k) / k
    sm = np.stack([np.convolve(ext[:, d], kernel, mode="same")[k:-k] for d in range(2)], axis=1)
    ij = grid.to_cell(sm)
    ok = free[ij[:, 0], ij[:, 1]]
    return np.where(ok[:, None], sm, pts), centre


def _resample(pts: np.ndarray, step: float) -> np.ndarray:
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] < step:
        return pts[:1]
    t = np.arange(0.0, s[-1], step)
    return np.stack([np.interp(t, s, pts[:, d]) for d in range(2)], axis=1)


def scan_trajectory(scan: Scan, *, seed: int = 0, spacing: float = 0.25, turn_deg: float = 15.0) -> list[Pose]:
    """Camera poses (T_s) of a plausible handheld scan of ``scan``; deterministic for ``seed``."""
    if spacing <= 0 or turn_deg <= 0:
        raise ValueError(f"spacing and turn_deg must be positive, got {spacing}, {turn_deg}")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 7]))
    grid = OccupancyGrid(scan, seed=int(seed))
    loop, centre = _loop_path(grid, rng)
    walk = _resample(loop, 0.01)
    s = np.arange(len(walk)) * 0.01
    inward = np.unwrap(np.arctan2(centre[1] - walk[:, 1], centre[0] - walk[:, 0]))
    lam_yaw, lam_pitch, lam_h = rng.uniform(2.5, 3.5), rng.uniform(1.5, 2.5), rng.uniform(3.0, 5.0)
    ph = rng.uniform(0, 2 * math.pi, 3)
    yaw = inward + math.radians(SWEEP_DEG) * np.sin(2 * math.pi * s / lam_yaw + ph[0])
    p_mid, p_amp = np.mean(PITCH_RANGE_DEG), 0.5 * np.ptp(PITCH_RANGE_DEG)
    pitch = np.radians(p_mid + p_amp * np.sin(2 * math.pi * s / lam_pitch + ph[1]))
    h_mid, h_amp = np.mean(HEIGHT_RANGE), 0.5 * np.ptp(HEIGHT_RANGE)
    height = grid.floor_z + h_mid + h_amp * np.sin(2 * math.pi * s / lam_h + ph[2])
    # Optical axes, to measure turn between kept frames without building every Pose.
    fwd = np.stack([np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), np.sin(pitch)], axis=1)
    right = np.stack([np.sin(yaw), -np.cos(yaw), np.zeros_like(yaw)], axis=1)
    rots = np.stack([right, np.cross(fwd, right), fwd], axis=2)  # (N, 3, 3) columns = camera axes
    keep = [0]
    turn = math.radians(turn_deg)
    for i in range(1, len(walk)):
        j = keep[-1]
        d = math.dist(walk[i], walk[j])
        c = (np.trace(rots[j].T @ rots[i]) - 1) / 2
        a = math.acos(min(1.0, max(-1.0, c)))
        if d / spacing + a / turn >= 1.0:
            keep.append(i)
    return [pose_from_yaw_pitch((walk[i, 0], walk[i, 1], height[i]), float(yaw[i]), float(pitch[i])) for i in keep]


def sequence_trajectory(scan: Scan) -> list[Pose]:
    """The scan's own recorded camera poses (3RScan ``sequence/``), in T_s, by frame index."""
    return [pose for _, pose in read_sequence(scan, skip_bad=True)]


def has_sequence(scan: Scan) -> bool:
    d = scan.sequence_dir
    return d is not None and any(d.glob("frame-*.pose.txt"))


def trajectory_for(scan: Scan, seed: int = 0) -> list[Pose]:
    """The recorded poses when the scan has a sequence, else a planned ``scan_trajectory``."""
    if has_sequence(scan):
        poses = sequence_trajectory(scan)
        if poses:
            return poses
    return scan_trajectory(scan, seed=seed)
