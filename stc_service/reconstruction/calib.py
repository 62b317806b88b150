"""The calibration of one camera as reconstruction sees it, and projection with distortion.

Reconstruction never imports ``drivers``: the I/O layer (``stc_service.jobs.capture_io``)
converts a rig config into :class:`CameraCalib` values. The model is OpenCV's: a world point
``X`` goes to camera coordinates ``x_cam = R X + t``, is divided by depth, distorted with
``dist`` (k1, k2, p1, p2[, k3[, k4, k5, k6[, s1..s4[, tx, ty]]]]) and mapped through ``K``.
Pixel (row i, column j) is centred on image point (u, v) = (j, i). As in OpenCV's
``projectPoints``, a skew entry K[0, 1] is ignored.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np

from stc_service.reconstruction.lens import COEFFICIENT_COUNTS, distort

_DIST_LENGTHS = COEFFICIENT_COUNTS


class CalibrationError(ValueError):
    """A camera calibration that reconstruction cannot use; the message names the camera."""


class Projection(NamedTuple):
    """uv : (N, 2) pixels; depth : (N,) metres; valid : (N,) bool."""

    uv: np.ndarray
    depth: np.ndarray
    valid: np.ndarray


def _frozen(array: np.ndarray) -> np.ndarray:
    array = np.array(array, dtype=np.float64)
    array.flags.writeable = False
    return array


@dataclass(frozen=True, eq=False)
class CameraCalib:
    """One calibrated camera.

    id : camera id
    K : (3, 3) float, intrinsics (pixels)
    dist : (n,) float, OpenCV distortion coefficients, n in {0, 4, 5, 8, 12, 14}
    R : (3, 3) float, world -> camera rotation
    t : (3,) float, world -> camera translation (metres)
    width, height : image size in pixels
    """

    id: str
    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    t: np.ndarray
    width: int
    height: int

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=np.float64)
        R = np.asarray(self.R, dtype=np.float64)
        t = np.asarray(self.t, dtype=np.float64).reshape(-1)
        dist = np.asarray(self.dist, dtype=np.float64).reshape(-1)
        where = f"camera {self.id}"
        if K.shape != (3, 3) or R.shape != (3, 3) or t.shape != (3,):
            raise CalibrationError(
                f"{where}: K and R must be (3, 3) and t (3,), got {K.shape}, {R.shape}, {t.shape}"
            )
        if len(dist) not in _DIST_LENGTHS:
            raise CalibrationError(
                f"{where}: dist must have one of {_DIST_LENGTHS} coefficients, got {len(dist)}"
            )
        if not all(np.isfinite(a).all() for a in (K, R, t, dist)):
            raise CalibrationError(f"{where}: calibration contains NaN or inf")
        if not (K[0, 0] > 0 and K[1, 1] > 0):
            raise CalibrationError(f"{where}: focal lengths K[0,0], K[1,1] must be > 0")
        if np.abs(R @ R.T - np.eye(3)).max() > 1e-5 or np.linalg.det(R) < 0:
            raise CalibrationError(f"{where}: R must be a rotation matrix (orthonormal, det +1)")
        if self.width < 1 or self.height < 1:
            raise CalibrationError(f"{where}: image size must be positive")
        object.__setattr__(self, "K", _frozen(K))
        object.__setattr__(self, "R", _frozen(R))
        object.__setattr__(self, "t", _frozen(t))
        object.__setattr__(self, "dist", _frozen(dist))
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))

    @property
    def center(self) -> np.ndarray:
        """Camera centre in world metres: (3,) float."""
        return -self.R.T @ self.t

    @property
    def focal(self) -> float:
        """Mean focal length in pixels."""
        return float(0.5 * (self.K[0, 0] + self.K[1, 1]))

    @property
    def shape(self) -> tuple[int, int]:
        """Image shape (height, width)."""
        return (self.height, self.width)

    def scaled(self, scale: float) -> CameraCalib:
        """The same camera at ``scale`` times the resolution (K scaled, distortion kept)."""
        width = max(1, round(self.width * scale))
        height = max(1, round(self.height * scale))
        K = self.K.copy()
        K[0] *= width / self.width
        K[1] *= height / self.height
        K[2] = (0.0, 0.0, 1.0)
        return CameraCalib(self.id, K, self.dist, self.R, self.t, width, height)

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """World points (N, 3) -> camera coordinates (N, 3), float32 if given float32."""
        return np.column_stack(self._to_camera_columns(points))

    def _to_camera_columns(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        p = np.asarray(points)
        if p.dtype != np.float32:
            p = p.astype(np.float64, copy=False)
        R = self.R.astype(p.dtype)
        t = self.t.astype(p.dtype)
        x, y, z = p[:, 0], p[:, 1], p[:, 2]
        # written out: a BLAS matmul with an inner size of 3 is slower and spins threads
        return (
            R[0, 0] * x + R[0, 1] * y + R[0, 2] * z + t[0],
            R[1, 0] * x + R[1, 1] * y + R[1, 2] * z + t[1],
            R[2, 0] * x + R[2, 1] * y + R[2, 2] * z + t[2],
        )

    def project(self, points: np.ndarray) -> Projection:
        """Project world points through the full camera model.

        points : (N, 3) float, world metres (float32 in, float32 out)
        returns : uv (N, 2) pixel coordinates; depth (N,) metres along the optical axis;
            valid (N,) bool — in front of the camera, inside the image (half a pixel of
            border) and where the distortion is still one-to-one (a point far outside the
            field of view can otherwise fold back into the image)
        """
        u, v, depth, valid = self.project_columns(points)
        return Projection(np.column_stack([u, v]), depth, valid)

    def project_columns(
        self, points: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`project` as u (N,), v (N,), depth (N,), valid (N,): the same values,
        without stacking u and v (the hull's inner loop reads them apart)."""
        xc, yc, depth = self._to_camera_columns(points)
        valid = depth > 1e-6
        inv = 1.0 / np.where(valid, depth, 1.0)
        x, y = xc * inv, yc * inv
        valid &= x * x + y * y <= self._max_r2
        u, v = self._distort(x, y)
        valid &= (u >= -0.5) & (u <= self.width - 0.5) & (v >= -0.5) & (v <= self.height - 0.5)
        return u, v, depth, valid

    def _distort(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Normalised undistorted coordinates (N,), (N,) -> pixel u (N,), v (N,)."""
        if len(x) == 0:
            return x.copy(), y.copy()
        K = self.K
        return distort(x, y, self.dist, (K[0, 0], K[1, 1]), (K[0, 2], K[1, 2]))

    @property
    def _max_r2(self) -> float:
        """Largest squared normalised radius where the distortion is still trustworthy.

        1.5 x the radius of the farthest image corner, cut where the radial factor stops
        growing with r (the fold-back point of the polynomial).
        """
        cached = self.__dict__.get("_max_r2_cache")
        if cached is not None:
            return float(cached)
        corners = np.array(
            [[0, 0], [self.width, 0], [0, self.height], [self.width, self.height]], np.float64
        )
        undist = cv2.undistortPoints(corners.reshape(-1, 1, 2), self.K, self.dist).reshape(-1, 2)
        limit = float((1.5 * np.linalg.norm(undist, axis=1).max()) ** 2)
        if len(self.dist):
            r = np.sqrt(np.linspace(0.0, limit, 512))
            u, v = self._distort(r, np.zeros_like(r))
            rd = np.hypot(u - self.K[0, 2], v - self.K[1, 2])
            falling = np.flatnonzero(np.diff(rd) <= 0)
            if len(falling):
                limit = float(r[falling[0]] ** 2)
        object.__setattr__(self, "_max_r2_cache", limit)
        return limit
