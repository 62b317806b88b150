"""CameraCalib: the full OpenCV camera model, checked against OpenCV itself."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stc_service.reconstruction.calib import CalibrationError, CameraCalib


def _look_at(center: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World -> camera R, t of a camera at ``center`` looking at ``target`` (+z up)."""
    forward = target - center
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    R = np.stack([right, down, forward])
    return R, -R @ center


def _camera(dist: list[float], rng: np.random.Generator) -> CameraCalib:
    R, t = _look_at(np.array([3.0, 0.5, 1.5]) + rng.normal(0, 0.1, 3), np.array([0.0, 0.0, 1.0]))
    K = np.array([[410.0, 0.3, 322.0], [0.0, 405.0, 238.0], [0.0, 0.0, 1.0]])
    return CameraCalib("cam", K, np.array(dist), R, t, 640, 480)


@pytest.mark.parametrize(
    "dist",
    [
        [],
        [-0.21, 0.07, 0.001, -0.002],
        [-0.21, 0.07, 0.001, -0.002, 0.01],
        [-0.21, 0.07, 0.001, -0.002, 0.01, 0.02, -0.01, 0.005],
        [-0.21, 0.07, 0.001, -0.002, 0.01, 0.0, 0.0, 0.0, 0.001, -0.001, 0.002, 0.0005],
    ],
)
def test_projection_matches_opencv(dist: list[float]) -> None:
    rng = np.random.default_rng(4)
    cam = _camera(dist, rng)
    points = np.array([0.0, 0.0, 1.0]) + rng.uniform(-0.8, 0.8, (500, 3))
    uv, depth, valid = cam.project(points)
    rvec, _ = cv2.Rodrigues(cam.R)
    expected, _ = cv2.projectPoints(points, rvec, cam.t, cam.K, cam.dist if len(dist) else None)
    assert valid.mean() > 0.9
    error = np.abs(uv - expected.reshape(-1, 2))[valid]
    assert error.max() < 1e-6
    assert np.allclose(depth, (points @ cam.R.T + cam.t)[:, 2])


def test_float32_projection_is_sub_millipixel() -> None:
    cam = _camera([-0.21, 0.07, 0.001, -0.002, 0.01], np.random.default_rng(1))
    points = np.random.default_rng(2).uniform(-0.5, 0.5, (1000, 3)) + [0, 0, 1.0]
    uv64, _, _ = cam.project(points)
    uv32, _, _ = cam.project(points.astype(np.float32))
    assert uv32.dtype == np.float32
    assert np.abs(uv64 - uv32).max() < 2e-3


def test_points_behind_outside_or_folded_back_are_not_valid() -> None:
    # barrel distortion whose polynomial folds back at r = 1.14, beyond the image corner
    # (r = 0.98): a point at r = 1.5 would otherwise land inside the image
    cam = _camera([-0.3, 0.02, 0.0, 0.0, 0.0], np.random.default_rng(3))

    def at(x: float, y: float, depth: float = 2.0) -> np.ndarray:
        return cam.R.T @ (np.array([x, y, 1.0]) * depth - cam.t)

    folded = at(1.2, 0.9)
    uv_folded = cam._distort(np.array([1.2]), np.array([0.9]))
    assert 0 <= uv_folded[0][0] < 640 and 0 <= uv_folded[1][0] < 480  # the trap is real
    points = np.stack([at(0.1, 0.1, -2.0), folded, at(0.75, 0.58), at(0.0, 0.0), at(3.0, 0.0)])
    _, _, valid = cam.project(points)
    assert valid.tolist() == [False, False, True, True, False]


def test_scaled_camera_projects_to_scaled_pixels() -> None:
    cam = _camera([-0.1, 0.02, 0.0, 0.0, 0.0], np.random.default_rng(5))
    small = cam.scaled(0.25)
    assert (small.width, small.height) == (160, 120)
    points = np.random.default_rng(6).uniform(-0.3, 0.3, (100, 3)) + [0, 0, 1.0]
    uv, _, _ = cam.project(points)
    uv_small, _, _ = small.project(points)
    assert np.abs(uv_small - uv * 0.25).max() < 1e-9


def test_bad_calibrations_are_rejected_with_the_camera_named() -> None:
    K = np.eye(3)
    with pytest.raises(CalibrationError, match="cam7.*rotation"):
        CameraCalib("cam7", K, np.zeros(5), 2 * np.eye(3), np.zeros(3), 10, 10)
    with pytest.raises(CalibrationError, match="cam7.*coefficients"):
        CameraCalib("cam7", K, np.zeros(3), np.eye(3), np.zeros(3), 10, 10)
    with pytest.raises(CalibrationError, match="NaN"):
        CameraCalib("cam7", K, np.zeros(5), np.eye(3), np.array([0.0, np.nan, 0.0]), 10, 10)
