"""Pinhole intrinsics, projection and depth back-projection (OpenCV conventions).

Pixel (u, v) integers are pixel centres: a point on the optical axis projects to
(cx, cy) exactly. Depth is z along the optical axis in metres, 0 = no hit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cgb.geometry.pose import Pose


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole camera intrinsics in pixels."""

    width: int
    """Image width in pixels."""
    height: int
    """Image height in pixels."""
    fx: float
    """Focal length along x, pixels."""
    fy: float
    """Focal length along y, pixels."""
    cx: float
    """Principal point x, pixels (pixel-centre convention)."""
    cy: float
    """Principal point y, pixels (pixel-centre convention)."""

    def __post_init__(self) -> None:
        vals = (self.width, self.height, self.fx, self.fy, self.cx, self.cy)
        if not all(np.isfinite(v) for v in vals):
            raise ValueError(f"Intrinsics: non-finite value in {vals}")
        if self.width <= 0 or self.height <= 0 or self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"Intrinsics: sizes and focal lengths must be positive, got {vals}")

    @classmethod
    def scannet(cls) -> Intrinsics:
        """ScanNet colour camera, the paper's memory/observation camera (1296x968)."""
        return cls(1296, 968, 1169.6, 1167.1, 646.3, 489.9)

    @classmethod
    def from_matrix(cls, k: np.ndarray, width: int, height: int) -> Intrinsics:
        """From a 3x3 (or 4x4) K matrix."""
        k = np.asarray(k, dtype=np.float64)
        return cls(int(width), int(height), float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]))

    @property
    def K(self) -> np.ndarray:  # noqa: N802 - the usual name
        """(3, 3) float64 camera matrix."""
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1]], dtype=np.float64)

    @property
    def shape(self) -> tuple[int, int]:
        """(height, width), numpy image order."""
        return (self.height, self.width)

    def scaled(self, width: int, height: int) -> Intrinsics:
        """The same camera at another resolution (pixel-centre aware scaling)."""
        sx, sy = width / self.width, height / self.height
        return Intrinsics(
            int(width),
            int(height),
            self.fx * sx,
            self.fy * sy,
            (self.cx + 0.5) * sx - 0.5,
            (self.cy + 0.5) * sy - 0.5,
        )

    def fov_deg(self) -> tuple[float, float]:
        """Horizontal and vertical field of view in degrees."""
        return (
            float(np.degrees(2 * np.arctan(self.width / (2 * self.fx)))),
            float(np.degrees(2 * np.arctan(self.height / (2 * self.fy)))),
        )

    # -- projection ------------------------------------------------------
    def project(self, points_world: np.ndarray, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
        """Project (N, 3) world points (metres) through camera ``pose``.

        Returns ``uv`` (N, 2) float64 pixel coordinates and ``z`` (N,) float64
        depth along the optical axis (<= 0 means behind the camera).
        """
        p_cam = pose.inverse().transform_points(points_world)
        z = p_cam[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.fx * p_cam[:, 0] / z + self.cx
            v = self.fy * p_cam[:, 1] / z + self.cy
        return np.stack([u, v], axis=1), z

    def in_image(self, uv: np.ndarray, z: np.ndarray | None = None) -> np.ndarray:
        """(N,) bool: pixel coordinates inside the image (and in front, if ``z`` given)."""
        u, v = uv[:, 0], uv[:, 1]
        ok = (u > -0.5) & (u < self.width - 0.5) & (v > -0.5) & (v < self.height - 0.5)
        if z is not None:
            ok &= z > 0
        return ok

    def pixel_rays(self) -> np.ndarray:
        """(H, W, 3) float32 camera-frame rays with z = 1 for every pixel centre."""
        u = (np.arange(self.width, dtype=np.float32) - self.cx) / self.fx
        v = (np.arange(self.height, dtype=np.float32) - self.cy) / self.fy
        rays = np.empty((self.height, self.width, 3), dtype=np.float32)
        rays[..., 0] = u[None, :]
        rays[..., 1] = v[:, None]
        rays[..., 2] = 1.0
        return rays

    def backproject(
        self, depth: np.ndarray, pose: Pose | None = None, mask: np.ndarray | None = None
    ) -> np.ndarray:
        """Back-project a depth image to (N, 3) float32 points.

        ``depth``: (H, W) float32 metres along the optical axis, 0 = no hit.
        ``mask``: optional (H, W) bool selecting pixels. Points are in world
        coordinates when ``pose`` is given, else in camera coordinates. Pixels
        with depth <= 0 are skipped.
        """
        depth = np.asarray(depth)
        if depth.shape != self.shape:
            raise ValueError(f"backproject: depth shape {depth.shape} != intrinsics {self.shape}")
        sel = depth > 0
        if mask is not None:
            if mask.shape != depth.shape:
                raise ValueError(f"backproject: mask shape {mask.shape} != depth {depth.shape}")
            sel &= mask
        vs, us = np.nonzero(sel)
        return self.backproject_pixels(us, vs, depth[vs, us], pose)

    def backproject_pixels(
        self, us: np.ndarray, vs: np.ndarray, z: np.ndarray, pose: Pose | None = None
    ) -> np.ndarray:
        """(N, 3) float32 points of pixels (``us``, ``vs``) at depths ``z`` (metres, > 0).

        World coordinates when ``pose`` is given; what ``backproject`` computes for its pixels.
        """
        z = np.asarray(z).astype(np.float32)
        x = (us.astype(np.float32) - np.float32(self.cx)) / np.float32(self.fx) * z
        y = (vs.astype(np.float32) - np.float32(self.cy)) / np.float32(self.fy) * z
        pts = np.stack([x, y, z], axis=1)
        if pose is None:
            return pts
        r = pose.rotation.astype(np.float32)
        t = pose.position.astype(np.float32)
        return pts @ r.T + t

    def to_dict(self) -> dict[str, float]:
        return {
            "width": self.width,
            "height": self.height,
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
        }

    @classmethod
    def from_dict(cls, d: dict) -> Intrinsics:
        return cls(int(d["width"]), int(d["height"]), float(d["fx"]), float(d["fy"]), float(d["cx"]), float(d["cy"]))
