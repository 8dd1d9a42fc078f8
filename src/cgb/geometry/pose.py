"""Camera poses: 4x4 camera-to-world transforms with OpenCV camera axes.

The camera looks along its +z axis, +x points right in the image and +y down.
World is the standardized scene frame (z up, metres). Yaw is the heading of the
camera's optical axis in the x-y plane, counter-clockwise from +x; pitch is the
elevation of the optical axis (positive looks up, negative looks down).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

_ORTHO_TOL = 1e-4


class PoseError(ValueError):
    """A matrix that is not a valid rigid camera-to-world transform."""


def rot_x(angle: float) -> np.ndarray:
    """(3, 3) rotation about the x axis by ``angle`` radians (right-handed)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=np.float64)


def rot_y(angle: float) -> np.ndarray:
    """(3, 3) rotation about the y axis by ``angle`` radians (right-handed)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=np.float64)


def rot_z(angle: float) -> np.ndarray:
    """(3, 3) rotation about the z (gravity) axis by ``angle`` radians."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=np.float64)


def _validate(m: np.ndarray, what: str) -> np.ndarray:
    m = np.asarray(m, dtype=np.float64)
    if m.shape != (4, 4):
        raise PoseError(f"{what}: expected a 4x4 matrix, got shape {m.shape}")
    if not np.all(np.isfinite(m)):
        raise PoseError(f"{what}: matrix has non-finite entries")
    if not np.allclose(m[3], [0, 0, 0, 1], atol=1e-6):
        raise PoseError(f"{what}: last row must be [0, 0, 0, 1], got {m[3].tolist()}")
    r = m[:3, :3]
    if not np.allclose(r.T @ r, np.eye(3), atol=_ORTHO_TOL) or np.linalg.det(r) < 0:
        raise PoseError(f"{what}: rotation block is not orthonormal with det +1")
    return m


@dataclass(frozen=True, eq=False)
class Pose:
    """A rigid camera-to-world transform (OpenCV camera axes, metres).

    Build with ``Pose.from_matrix``, ``Pose.from_rt``, ``look_at`` or
    ``pose_from_yaw_pitch``; the constructor validates its matrix.
    """

    _m: np.ndarray
    """(4, 4) float64 camera-to-world matrix (read-only)."""

    def __post_init__(self) -> None:
        m = _validate(self._m, "Pose").copy()
        # Re-orthonormalise so that long compositions do not drift.
        u, _, vt = np.linalg.svd(m[:3, :3])
        m[:3, :3] = u @ vt
        m.setflags(write=False)
        object.__setattr__(self, "_m", m)

    # -- construction ---------------------------------------------------
    @classmethod
    def from_matrix(cls, m: Sequence[Sequence[float]] | np.ndarray) -> Pose:
        """Pose from a 4x4 camera-to-world matrix; raises ``PoseError`` if invalid."""
        return cls(np.asarray(m, dtype=np.float64))

    @classmethod
    def from_rt(cls, rotation: np.ndarray, translation: Sequence[float]) -> Pose:
        """Pose from a (3, 3) rotation and a (3,) camera position in metres."""
        m = np.eye(4)
        m[:3, :3] = np.asarray(rotation, dtype=np.float64)
        m[:3, 3] = np.asarray(translation, dtype=np.float64)
        return cls(m)

    @classmethod
    def identity(cls) -> Pose:
        return cls(np.eye(4))

    # -- accessors -------------------------------------------------------
    @property
    def matrix(self) -> np.ndarray:
        """(4, 4) float64 camera-to-world matrix (a writable copy)."""
        return self._m.copy()

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) float64 camera-to-world rotation; columns are camera axes in world."""
        return self._m[:3, :3].copy()

    @property
    def position(self) -> np.ndarray:
        """(3,) float64 camera centre in world coordinates, metres."""
        return self._m[:3, 3].copy()

    @property
    def forward(self) -> np.ndarray:
        """(3,) unit optical axis (camera +z) in world coordinates."""
        return self._m[:3, 2].copy()

    @property
    def yaw(self) -> float:
        """Heading of the optical axis in the x-y plane, radians CCW from +x."""
        f = self._m[:3, 2]
        if math.hypot(f[0], f[1]) < 1e-9:
            # Straight up/down: the heading is where the image bottom (up) or top (down) points.
            f = self._m[:3, 1] * np.sign(f[2])
        return math.atan2(f[1], f[0])

    @property
    def pitch(self) -> float:
        """Elevation of the optical axis, radians (positive up)."""
        return math.asin(float(np.clip(self._m[2, 2], -1.0, 1.0)))

    # -- algebra ------------------------------------------------------------
    def inverse(self) -> Pose:
        """The world-to-camera transform as a Pose."""
        r = self._m[:3, :3]
        return Pose.from_rt(r.T, -r.T @ self._m[:3, 3])

    def __matmul__(self, other: Pose) -> Pose:
        if not isinstance(other, Pose):
            return NotImplemented
        return Pose(self._m @ other._m)

    def transform_points(self, points: np.ndarray) -> np.ndarray:
        """Apply the transform to (N, 3) points; returns (N, 3) float64."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        return p @ self._m[:3, :3].T + self._m[:3, 3]

    def yawed(self, angle: float) -> Pose:
        """Turn about the world's gravity axis through the camera centre by ``angle`` rad."""
        r = rot_z(angle) @ self._m[:3, :3]
        return Pose.from_rt(r, self._m[:3, 3])

    def pitched(self, angle: float) -> Pose:
        """Tilt about the camera's own x axis; positive ``angle`` (rad) looks up."""
        # OpenCV y points down: a right-handed turn about +x moves the optical axis
        # towards -y, i.e. up in the image.
        return Pose.from_rt(self._m[:3, :3] @ rot_x(angle), self._m[:3, 3])

    def rotated_local(self, rotation: np.ndarray) -> Pose:
        """Right-multiply by a (3, 3) rotation expressed in camera axes."""
        return Pose.from_rt(self._m[:3, :3] @ np.asarray(rotation), self._m[:3, 3])

    def moved_to(self, position: Sequence[float]) -> Pose:
        """Same orientation at another camera centre."""
        return Pose.from_rt(self._m[:3, :3], position)

    def translated_local(self, offset: Sequence[float]) -> Pose:
        """Move by an (3,) offset expressed in camera axes (e.g. (0, 0, -0.45) backs off)."""
        return self.moved_to(self._m[:3, 3] + self._m[:3, :3] @ np.asarray(offset, float))

    def allclose(self, other: Pose, atol: float = 1e-6) -> bool:
        return bool(np.allclose(self._m, other._m, atol=atol))

    def to_list(self) -> list[list[float]]:
        """Row-major nested lists, for JSON."""
        return self._m.tolist()

    def __repr__(self) -> str:
        p = self._m[:3, 3]
        return (
            f"Pose(pos=({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}), "
            f"yaw={math.degrees(self.yaw):.1f}deg, pitch={math.degrees(self.pitch):.1f}deg)"
        )


def look_at(eye: Sequence[float], target: Sequence[float], up: Sequence[float] = (0, 0, 1)) -> Pose:
    """Camera at ``eye`` whose optical axis points at ``target`` (OpenCV axes, world up ``up``)."""
    eye_a = np.asarray(eye, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - eye_a
    n = np.linalg.norm(z)
    if n < 1e-9:
        raise PoseError("look_at: eye and target coincide")
    z /= n
    up_a = np.asarray(up, dtype=np.float64)
    x = np.cross(z, up_a)  # camera right = forward x up
    if np.linalg.norm(x) < 1e-6:  # looking along the up axis: pick any right vector
        x = np.cross(z, [0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.cross(z, [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)  # camera down
    return Pose.from_rt(np.stack([x, y, z], axis=1), eye_a)


def pose_from_yaw_pitch(position: Sequence[float], yaw: float, pitch: float = 0.0) -> Pose:
    """Upright camera (no roll) at ``position``, heading ``yaw`` rad CCW from +x, ``pitch`` rad up."""
    f = np.array(
        [math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), math.sin(pitch)]
    )
    x = np.array([math.sin(yaw), -math.cos(yaw), 0.0])  # right, horizontal
    y = np.cross(f, x)
    return Pose.from_rt(np.stack([x, y, f], axis=1), position)


def rotation_angle(a: Pose | np.ndarray, b: Pose | np.ndarray) -> float:
    """Angle (radians) of the relative rotation R_a^T R_b via the trace formula, clipped."""
    ra = a.rotation if isinstance(a, Pose) else np.asarray(a)[:3, :3]
    rb = b.rotation if isinstance(b, Pose) else np.asarray(b)[:3, :3]
    c = (np.trace(ra.T @ rb) - 1.0) / 2.0
    return float(math.acos(float(np.clip(c, -1.0, 1.0))))
