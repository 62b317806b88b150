"""Per-camera intrinsics and lens distortion from that camera's board sightings (OpenCV)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from stc_service.calibration.board import BoardSpec
from stc_service.calibration.camera_model import rotations
from stc_service.calibration.detect import Sighting
from stc_service.calibration.errors import CalibrationError


class CameraCalibrationError(CalibrationError):
    """One camera could not be calibrated; ``reason`` is what the report prints."""

    def __init__(self, camera_id: str, reason: str) -> None:
        super().__init__(f"camera {camera_id}: {reason}")
        self.camera_id = camera_id
        self.reason = reason


@dataclass(frozen=True)
class IntrinsicsOptions:
    """min_sightings : board views a camera needs, >= 3
    fix_k3 : keep k3 = 0 (the 6th-order term is poorly determined by low-resolution views)
    fix_tangential : keep p1 = p2 = 0
    outlier_rms_px : a sighting whose RMS exceeds this and 3x the median is dropped
    """

    min_sightings: int = 4
    fix_k3: bool = True
    fix_tangential: bool = False
    outlier_rms_px: float = 1.5


@dataclass(frozen=True, eq=False)
class IntrinsicsResult:
    """K : (3, 3), dist : (5,) (k1, k2, p1, p2, k3); board poses in the camera per sighting,
    ``R_cam_board`` (S, 3, 3) and ``t_cam_board`` (S, 3), in the order of ``sightings``."""

    camera_id: str
    K: np.ndarray
    dist: np.ndarray
    rms_px: float
    sightings: tuple[Sighting, ...]
    rejected: tuple[Sighting, ...]
    R_cam_board: np.ndarray
    t_cam_board: np.ndarray


def calibrate_intrinsics(
    camera_id: str,
    sightings: Sequence[Sighting],
    spec: BoardSpec,
    image_size: tuple[int, int],
    options: IntrinsicsOptions | None = None,
) -> IntrinsicsResult:
    """Zhang's method on the sightings of one camera, with one round of outlier rejection.

    image_size : (width, height) pixels
    Raises :class:`CameraCalibrationError` with the reason when it cannot.
    """
    options = options or IntrinsicsOptions()
    views = list(sightings)
    if len(views) < options.min_sightings:
        raise CameraCalibrationError(
            camera_id,
            f"{len(views)} usable board sighting(s), needs {options.min_sightings}; "
            "show it the board in more places and tilts",
        )
    result = _calibrate(camera_id, views, spec, image_size, options, ())
    per_view = _per_view_rms(result, spec)
    limit = max(options.outlier_rms_px, 3.0 * float(np.median(per_view)))
    keep = per_view <= limit
    if not keep.all() and keep.sum() >= options.min_sightings:
        kept = [v for v, k in zip(result.sightings, keep, strict=True) if k]
        dropped = tuple(v for v, k in zip(result.sightings, keep, strict=True) if not k)
        result = _calibrate(camera_id, kept, spec, image_size, options, dropped)
    return result


def _flags(options: IntrinsicsOptions) -> int:
    flags = 0
    if options.fix_k3:
        flags |= cv2.CALIB_FIX_K3
    if options.fix_tangential:
        flags |= cv2.CALIB_ZERO_TANGENT_DIST
    return flags


def _calibrate(
    camera_id: str,
    views: list[Sighting],
    spec: BoardSpec,
    image_size: tuple[int, int],
    options: IntrinsicsOptions,
    rejected: tuple[Sighting, ...],
) -> IntrinsicsResult:
    board_points = spec.corner_points()
    object_points = [board_points[v.corner_ids].astype(np.float32) for v in views]
    image_points = [v.corners.astype(np.float32).reshape(-1, 1, 2) for v in views]
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-10)
    try:
        rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(
            object_points,
            image_points,
            image_size,
            None,
            None,
            flags=_flags(options),
            criteria=criteria,
        )
    except cv2.error as exc:
        raise CameraCalibrationError(
            camera_id, f"OpenCV could not calibrate from {len(views)} sightings ({exc.err})"
        ) from None
    dist = np.asarray(dist, dtype=np.float64).ravel()
    full = np.zeros(5)
    full[: min(5, len(dist))] = dist[:5]
    if not (np.isfinite(K).all() and K[0, 0] > 0 and K[1, 1] > 0):
        raise CameraCalibrationError(camera_id, "the intrinsics came out degenerate")
    return IntrinsicsResult(
        camera_id=camera_id,
        K=np.asarray(K, dtype=np.float64),
        dist=full,
        rms_px=float(rms),
        sightings=tuple(views),
        rejected=rejected,
        R_cam_board=rotations(np.asarray(rvecs).reshape(-1, 3)),
        t_cam_board=np.asarray(tvecs, dtype=np.float64).reshape(-1, 3),
    )


def _per_view_rms(result: IntrinsicsResult, spec: BoardSpec) -> np.ndarray:
    """RMS reprojection error of every sighting: (S,) float64 pixels."""
    board_points = spec.corner_points()
    out = np.empty(len(result.sightings))
    for k, view in enumerate(result.sightings):
        rvec, _ = cv2.Rodrigues(result.R_cam_board[k])
        projected, _ = cv2.projectPoints(
            board_points[view.corner_ids], rvec, result.t_cam_board[k], result.K, result.dist
        )
        residual = projected.reshape(-1, 2) - view.corners
        out[k] = float(np.sqrt(np.mean(np.sum(residual**2, axis=1))))
    return out
