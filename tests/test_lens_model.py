"""One lens model, pinned against cv2.projectPoints for every coefficient count it takes;
the simulator's renderer keeps its own copy (drivers may not import stc_service), pinned
here to the same numbers."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from drivers.sim.render import _distort as sim_distort
from stc_service.calibration.camera_model import intrinsics_vector, project_camera_points
from stc_service.reconstruction.calib import CameraCalib
from stc_service.reconstruction.lens import COEFFICIENT_COUNTS, distort, project_normalized

K = np.array([[820.0, 0.0, 331.5], [0.0, 815.0, 242.25], [0.0, 0.0, 1.0]])
# a strong but one-to-one lens: every term OpenCV knows, small enough to stay monotonic
FULL = np.array(
    [-0.21, 0.07, 0.0011, -0.0007, -0.012, 0.03, -0.01, 0.004]
    + [0.0012, -0.0004, 0.0009, 0.0003, 0.002, -0.0015]
)


def _coefficients(count: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return FULL[:count] * rng.uniform(0.5, 1.5, count)


def _normalized(seed: int, n: int = 500) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-0.45, 0.45, (n, 2))


def _opencv(points: np.ndarray, dist: np.ndarray) -> np.ndarray:
    homogeneous = np.column_stack([points, np.ones(len(points))])
    uv, _ = cv2.projectPoints(homogeneous, np.zeros(3), np.zeros(3), K, dist)
    return uv.reshape(-1, 2)


@pytest.mark.parametrize("count", COEFFICIENT_COUNTS)
def test_the_lens_model_is_opencvs_for_every_coefficient_count(count: int) -> None:
    dist, points = _coefficients(count, seed=count), _normalized(seed=100 + count)
    want = _opencv(points, dist)
    assert np.abs(project_normalized(points, K, dist) - want).max() < 1e-6
    # float32 in, float32 out, within a hundredth of a pixel
    u, v = distort(
        points[:, 0].astype(np.float32),
        points[:, 1].astype(np.float32),
        dist,
        (K[0, 0], K[1, 1]),
        (K[0, 2], K[1, 2]),
    )
    assert u.dtype == np.float32 and np.abs(np.column_stack([u, v]) - want).max() < 1e-2
    # the simulator's copy draws the same pixels
    assert np.abs(sim_distort(points, K, dist) - want).max() < 1e-6


@pytest.mark.parametrize("count", COEFFICIENT_COUNTS)
def test_reconstruction_projects_through_it(count: int) -> None:
    dist = _coefficients(count, seed=20 + count)
    cam = CameraCalib("c0", K, dist, np.eye(3), np.zeros(3), 663, 485)
    points = np.column_stack([_normalized(seed=40 + count) * 3.0, np.full(500, 3.0)])
    projection = cam.project(points)
    want = _opencv(points[:, :2] / 3.0, dist)
    inside = projection.valid
    assert inside.sum() > 250  # the rest fall outside the 663 x 485 image
    assert np.abs(projection.uv[inside] - want[inside]).max() < 1e-6


def test_calibration_projects_through_it_per_point() -> None:
    dist = _coefficients(5, seed=5)
    points = np.column_stack([_normalized(seed=6) * 2.0, np.full(500, 2.0)])
    intrinsics = np.repeat(intrinsics_vector(K, dist)[None, :], 500, axis=0)
    got = project_camera_points(points, intrinsics)
    assert np.abs(got - _opencv(points[:, :2] / 2.0, dist)).max() < 1e-6


@pytest.mark.parametrize("count", (1, 3, 6, 13))
def test_a_count_opencv_does_not_take_is_refused(count: int) -> None:
    with pytest.raises(ValueError, match="distortion coefficients"):
        project_normalized(_normalized(seed=1, n=3), K, np.zeros(count))
