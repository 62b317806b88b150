"""Visual hull: exact silhouettes of a sphere in distorted cameras, recovered in 3D."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stc_service.reconstruction.calib import CameraCalib
from stc_service.reconstruction.errors import FailureReason, ReconstructionError
from stc_service.reconstruction.hull import (
    HullParams,
    SilhouetteView,
    VolumeBox,
    hull_values,
    visual_hull,
)
from stc_service.reconstruction.mesh import surface_points
from stc_service.reconstruction.silhouette import signed_distance

WIDTH, HEIGHT, FOCAL = 240, 180, 230.0
DIST = np.array([-0.18, 0.06, 0.0008, -0.0005, 0.0])


def _ring_cameras(n: int, dist: np.ndarray = DIST) -> list[CameraCalib]:
    """``n`` cameras on three rings 3 m out, looking at (0, 0, 0.9)."""
    cams = []
    target = np.array([0.0, 0.0, 0.9])
    for k in range(n):
        angle = 2 * np.pi * k / n + 0.3 * (k % 3)
        height = (0.5, 1.5, 2.6)[k % 3]
        center = np.array([3.0 * np.cos(angle), 3.0 * np.sin(angle), height])
        forward = target - center
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        R = np.stack([right, np.cross(forward, right), forward])
        K = np.array([[FOCAL, 0, WIDTH / 2 - 0.3], [0, FOCAL, HEIGHT / 2 + 0.2], [0, 0, 1]])
        cams.append(CameraCalib(f"c{k:02d}", K, dist, R, -R @ center, WIDTH, HEIGHT))
    return cams


def _sphere_mask(cam: CameraCalib, center: np.ndarray, radius: float) -> np.ndarray:
    """Pixels whose ray (through the lens distortion) hits the sphere: (H, W) bool."""
    cols, rows = np.meshgrid(np.arange(cam.width, dtype=np.float64), np.arange(cam.height))
    pixels = np.column_stack([cols.ravel(), rows.ravel()]).reshape(-1, 1, 2)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-12)
    iterate = getattr(cv2, "undistortPointsIter", None)  # OpenCV 4; 5 folded it in
    if iterate is not None:
        xy = iterate(pixels, cam.K, cam.dist, None, None, criteria).reshape(-1, 2)
    else:
        xy = cv2.undistortPoints(pixels, cam.K, cam.dist, None, None, None, criteria)
        xy = xy.reshape(-1, 2)
    rays = np.column_stack([xy, np.ones(len(xy))]) @ cam.R  # camera -> world directions
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    oc = cam.center - center
    b = rays @ oc
    disc = b * b - (oc @ oc - radius * radius)
    return (disc > 0).reshape(cam.height, cam.width)


def _views(cams: list[CameraCalib], center: np.ndarray, radius: float) -> list[SilhouetteView]:
    return [SilhouetteView(c, signed_distance(_sphere_mask(c, center, radius))) for c in cams]


CENTER = np.array([0.1, -0.05, 0.8])
RADIUS = 0.3


@pytest.fixture(scope="module")
def cameras() -> list[CameraCalib]:
    return _ring_cameras(24)


@pytest.fixture(scope="module")
def views(cameras: list[CameraCalib]) -> list[SilhouetteView]:
    return _views(cameras, CENTER, RADIUS)


def _radial_error(field: object) -> np.ndarray:
    points, _ = surface_points(field)  # type: ignore[arg-type]
    return np.linalg.norm(points - CENTER, axis=1) - RADIUS


def test_hull_of_a_sphere_is_within_a_fraction_of_a_pixel(views: list[SilhouetteView]) -> None:
    field = visual_hull(views, VolumeBox(), HullParams(voxel_size=0.01, max_missed_views=0))
    error = _radial_error(field)
    # one pixel is about 1.3 cm at 3 m; 24 views bound a sphere to a few millimetres
    assert np.abs(error).mean() < 0.004
    assert np.abs(error).max() < 0.015
    assert field.stats["hull_volume_m3"] == pytest.approx(4 / 3 * np.pi * RADIUS**3, rel=0.06)


def test_coarse_to_fine_evaluates_only_near_the_surface(views: list[SilhouetteView]) -> None:
    params = HullParams(voxel_size=0.01, levels=4, max_missed_views=0)
    field = visual_hull(views, VolumeBox(), params)
    dense = np.prod(np.ceil((np.array(VolumeBox().hi) - np.array(VolumeBox().lo)) / 0.01))
    assert field.stats["hull_voxels_evaluated"] < 0.05 * dense
    assert field.exact.sum() < 0.6 * field.values.size


def test_distortion_is_part_of_the_model() -> None:
    strong = np.array([-0.32, 0.09, 0.0, 0.0, 0.0])
    cameras = _ring_cameras(24, strong)
    center, radius = np.array([0.35, 0.25, 0.5]), 0.25  # off the optical axes
    views = _views(cameras, center, radius)
    no_distortion = [
        SilhouetteView(
            CameraCalib(c.id, c.K, np.zeros(5), c.R, c.t, WIDTH, HEIGHT), v.signed_distance
        )
        for c, v in zip(cameras, views, strict=True)
    ]
    params = HullParams(voxel_size=0.01, max_missed_views=0)

    def error(vs: list[SilhouetteView]) -> float:
        points, _ = surface_points(visual_hull(vs, VolumeBox(), params))
        return float(np.abs(np.linalg.norm(points - center, axis=1) - radius).mean())

    with_model, without = error(views), error(no_distortion)
    assert with_model < 0.004
    assert without > max(2 * with_model, 0.005)


def test_a_bad_view_is_tolerated_with_k_equal_one(cameras: list[CameraCalib]) -> None:
    views = _views(cameras, CENTER, RADIUS)
    blank = np.zeros((HEIGHT, WIDTH), bool)
    wrong = _sphere_mask(cameras[5], CENTER + [0.4, 0.0, 0.0], 0.15)  # another object
    views[3] = SilhouetteView(cameras[3], signed_distance(blank))
    views[5] = SilhouetteView(cameras[5], signed_distance(wrong))
    with pytest.raises(ReconstructionError) as info:
        visual_hull(views, VolumeBox(), HullParams(voxel_size=0.01, max_missed_views=0))
    assert info.value.reason in (FailureReason.NO_PERSON, FailureReason.TOO_FEW_VIEWS)
    tolerant = visual_hull(views, VolumeBox(), HullParams(voxel_size=0.01, max_missed_views=2))
    assert np.abs(_radial_error(tolerant)).mean() < 0.006


def test_missing_views_leave_a_good_hull(cameras: list[CameraCalib]) -> None:
    views = _views(cameras, CENTER, RADIUS)
    kept = [v for k, v in enumerate(views) if k not in (1, 7, 12, 18)]
    field = visual_hull(kept, VolumeBox(), HullParams(voxel_size=0.01))
    assert np.abs(_radial_error(field)).mean() < 0.006


def test_person_past_the_volume_side_is_an_error(cameras: list[CameraCalib]) -> None:
    views = _views(cameras, np.array([0.85, 0.0, 0.8]), RADIUS)
    with pytest.raises(ReconstructionError, match=r"\+x") as info:
        visual_hull(views, VolumeBox(), HullParams(voxel_size=0.02))
    assert info.value.reason is FailureReason.OUTSIDE_VOLUME


def test_too_few_views_and_empty_silhouettes(cameras: list[CameraCalib]) -> None:
    views = _views(cameras[:3], CENTER, RADIUS)
    with pytest.raises(ReconstructionError) as info:
        visual_hull(views, VolumeBox(), HullParams(min_views=6))
    assert info.value.reason is FailureReason.TOO_FEW_VIEWS
    blank = [SilhouetteView(c, signed_distance(np.zeros((HEIGHT, WIDTH), bool))) for c in cameras]
    with pytest.raises(ReconstructionError) as info:
        visual_hull(blank, VolumeBox(), HullParams(voxel_size=0.02))
    assert info.value.reason is FailureReason.NO_PERSON


def test_silhouette_pinholes_leave_no_bubbles_inside(cameras: list[CameraCalib]) -> None:
    views = _views(cameras, CENTER, RADIUS)
    # the same world ray through the sphere's centre missing in two views: their cones
    # cross inside the sphere and would leave a bubble
    for k in (0, 1):
        mask = views[k].signed_distance > 0
        uv, _, _ = cameras[k].project(CENTER[None, :])
        u, v = np.round(uv[0]).astype(int)
        mask[v - 1 : v + 2, u - 1 : u + 2] = False
        views[k] = SilhouetteView(cameras[k], signed_distance(mask))
    field = visual_hull(views, VolumeBox(), HullParams(voxel_size=0.01, max_missed_views=1))
    assert field.stats["hull_cavity_voxels_filled"] > 0
    assert field.values[tuple(np.round((CENTER - field.corner) / 0.01 - 0.5).astype(int))] > 0


def test_hull_values_count_only_cameras_that_see_the_point(
    cameras: list[CameraCalib], views: list[SilhouetteView]
) -> None:
    inside_far = np.array([[0.1, -0.05, 0.8], [0.0, 0.0, -3.0]])  # the second: seen by none
    values = hull_values(inside_far, views, max_missed=0, min_views=4)
    assert values[0] == pytest.approx(RADIUS, abs=0.02)
    assert values[1] < -100
