"""The camera model every calibration module shares: OpenCV pinhole + (k1, k2, p1, p2, k3).

A world point X goes to camera coordinates ``x_cam = R X + t`` (R world -> camera), is
divided by depth, distorted and mapped through K. Everything is vectorised so that a
bundle adjustment can project tens of thousands of observations, each with its own
camera, in one call.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from stc_service.reconstruction.lens import distort

DIST_SIZE = 5


@dataclass(frozen=True, eq=False)
class CameraModel:
    """One calibrated camera.

    K : (3, 3) float64, dist : (5,) float64 (k1, k2, p1, p2, k3)
    R : (3, 3) float64 world -> camera, t : (3,) float64 metres
    """

    id: str
    width: int
    height: int
    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    t: np.ndarray

    def __post_init__(self) -> None:
        dist = np.zeros(DIST_SIZE)
        given = np.asarray(self.dist, dtype=np.float64).ravel()[:DIST_SIZE]
        dist[: len(given)] = given
        object.__setattr__(self, "K", np.asarray(self.K, dtype=np.float64).reshape(3, 3))
        object.__setattr__(self, "dist", dist)
        object.__setattr__(self, "R", np.asarray(self.R, dtype=np.float64).reshape(3, 3))
        object.__setattr__(self, "t", np.asarray(self.t, dtype=np.float64).reshape(3))

    @property
    def center(self) -> np.ndarray:
        """Camera centre in world metres: (3,) float64."""
        return -self.R.T @ self.t

    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixels of world points: (N, 3) -> (N, 2) float64 (no visibility test)."""
        cam = np.asarray(points, dtype=np.float64) @ self.R.T + self.t
        return project_camera_points(cam, intrinsics_vector(self.K, self.dist)[None, :])

    def with_pose(self, R: np.ndarray, t: np.ndarray) -> CameraModel:
        return CameraModel(self.id, self.width, self.height, self.K, self.dist, R, t)


def intrinsics_vector(K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """(fx, fy, cx, cy, k1, k2, p1, p2, k3): (9,) float64."""
    d = np.zeros(DIST_SIZE)
    given = np.asarray(dist, dtype=np.float64).ravel()[:DIST_SIZE]
    d[: len(given)] = given
    return np.concatenate([[K[0, 0], K[1, 1], K[0, 2], K[1, 2]], d])


def intrinsics_from_vector(vector: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(9,) -> K (3, 3), dist (5,)."""
    fx, fy, cx, cy = vector[:4]
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    return K, np.asarray(vector[4:9], dtype=np.float64).copy()


def project_camera_points(points_cam: np.ndarray, intrinsics: np.ndarray) -> np.ndarray:
    """Pixels of camera-frame points, each with its own intrinsics.

    points_cam : (N, 3) float, camera coordinates (z > 0 in front)
    intrinsics : (N, 9) or (1, 9) float, rows of ``intrinsics_vector``
    returns : (N, 2) float64
    """
    z = points_cam[:, 2]
    x = points_cam[:, 0] / z
    y = points_cam[:, 1] / z
    u, v = distort(
        x,
        y,
        intrinsics[:, 4:9],
        (intrinsics[:, 0], intrinsics[:, 1]),
        (intrinsics[:, 2], intrinsics[:, 3]),
    )
    return np.column_stack([u, v])


def rotations(rvecs: np.ndarray) -> np.ndarray:
    """Rotation vectors (N, 3) -> matrices (N, 3, 3)."""
    return Rotation.from_rotvec(np.asarray(rvecs, dtype=np.float64).reshape(-1, 3)).as_matrix()


def rotation_vector(R: np.ndarray) -> np.ndarray:
    """(3, 3) -> (3,) rotation vector."""
    return Rotation.from_matrix(np.asarray(R, dtype=np.float64)).as_rotvec()


def rotation_angle_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """The angle of R_a R_b^T, degrees."""
    cos = (np.trace(np.asarray(R_a) @ np.asarray(R_b).T) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def invert(R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The inverse of the rigid transform x -> R x + t."""
    return R.T, -R.T @ t


def compose(
    R_ab: np.ndarray, t_ab: np.ndarray, R_bc: np.ndarray, t_bc: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(a <- b) o (b <- c) = (a <- c) for transforms x_a = R_ab x_b + t_ab."""
    return R_ab @ R_bc, R_ab @ t_bc + t_ab
