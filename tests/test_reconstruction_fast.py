"""The fast path's pieces against the reference computations they replace.

Windowed signed distances, the running minima of the hull field, the coarse-to-fine loose
hull, the sampled broken-transfer check, the marching-cubes mesher on a sphere's hull, and
the lossless capture formats. (The whole fast frame against the reference frame is in
``test_reconstruction_pipeline.py``, on its rendered frame.)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from drivers.recording import encode_image, read_image
from stc_service.reconstruction.calib import CameraCalib
from stc_service.reconstruction.coarse_to_fine import sampled_garbled_fraction, window_camera
from stc_service.reconstruction.hull import (
    HullParams,
    SilhouetteView,
    VolumeBox,
    hull_values,
    inside_grid,
    visual_hull,
)
from stc_service.reconstruction.marching import marching_mesh
from stc_service.reconstruction.mesh import is_watertight, mesh_volume
from stc_service.reconstruction.pipeline import garbled_fraction
from stc_service.reconstruction.silhouette import signed_distance

WIDTH, HEIGHT, FOCAL = 160, 120, 150.0
CENTER = np.array([0.05, -0.1, 0.8])
RADIUS = 0.3


def _cameras(n: int) -> list[CameraCalib]:
    """``n`` cameras on a ring 3 m out, with lens distortion, looking at (0, 0, 0.8)."""
    cams = []
    for k in range(n):
        angle = 2 * np.pi * k / n
        center = np.array([3.0 * np.cos(angle), 3.0 * np.sin(angle), (0.6, 1.6)[k % 2]])
        forward = np.array([0.0, 0.0, 0.8]) - center
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        R = np.stack([right, np.cross(forward, right), forward])
        K = np.array([[FOCAL, 0, WIDTH / 2], [0, FOCAL, HEIGHT / 2], [0, 0, 1]])
        dist = np.array([-0.1, 0.02, 0.0, 0.0, 0.0])
        cams.append(CameraCalib(f"c{k:02d}", K, dist, R, -R @ center, WIDTH, HEIGHT))
    return cams


def _sphere_mask(cam: CameraCalib) -> np.ndarray:
    """Pixels whose projected distance to the sphere's projected centre is within its
    projected radius (a disc: exact enough to test sampling, not geometry)."""
    uv, depth, _ = cam.project(CENTER[None].astype(np.float32))
    r_px = RADIUS * cam.focal / float(depth[0])
    rows, cols = np.mgrid[0 : cam.height, 0 : cam.width]
    return (cols - uv[0, 0]) ** 2 + (rows - uv[0, 1]) ** 2 <= r_px**2


@pytest.fixture(scope="module")
def cameras() -> list[CameraCalib]:
    return _cameras(12)


@pytest.fixture(scope="module")
def views(cameras: list[CameraCalib]) -> list[SilhouetteView]:
    return [SilhouetteView(c, signed_distance(_sphere_mask(c))) for c in cameras]


def _windowed(view: SilhouetteView, margin: int) -> SilhouetteView:
    mask = view.signed_distance > 0
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    r0, c0 = max(rows[0] - margin, 0), max(cols[0] - margin, 0)
    r1, c1 = rows[-1] + margin + 1, cols[-1] + margin + 1
    return SilhouetteView(view.camera, signed_distance(mask[r0:r1, c0:c1]), (int(c0), int(r0)))


def _points(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return (CENTER + rng.uniform(-0.6, 0.6, size=(n, 3))).astype(np.float32)


def test_a_windowed_distance_matches_the_whole_image_inside_and_bounds_it_outside(
    views: list[SilhouetteView],
) -> None:
    view = views[0]
    small = _windowed(view, margin=6)
    rng = np.random.default_rng(1)
    uv = np.column_stack([rng.uniform(0, WIDTH - 1, 4000), rng.uniform(0, HEIGHT - 1, 4000)])
    full, windowed = view.sample(uv), small.sample(uv)
    h, w = small.signed_distance.shape
    col, row = small.offset
    local = uv - (col, row)
    within = (local[:, 0] >= 0) & (local[:, 0] <= w - 1) & (local[:, 1] >= 0)
    within &= local[:, 1] <= h - 1
    assert within.sum() > 200 and (~within).sum() > 200
    np.testing.assert_allclose(windowed[within], full[within], atol=1e-4)
    # outside the window: outside the silhouette, never farther than the true distance
    assert (windowed[~within] < 0).all()
    assert (windowed[~within] >= full[~within] - 1e-3).all()


def test_the_running_minima_give_the_partitioned_hull_field(views: list[SilhouetteView]) -> None:
    points = _points(5000, seed=2)
    per_view = np.full((len(views), len(points)), np.inf, dtype=np.float32)
    for row, view in enumerate(views):
        uv, depth, valid = view.camera.project(points)
        per_view[row, valid] = view.sample(uv[valid]) * depth[valid] / view.camera.focal
    seen = np.isfinite(per_view).sum(axis=0)
    for k in (0, 1):
        expected = np.where(seen >= 4, np.partition(per_view, k, axis=0)[k], -1e3)
        np.testing.assert_allclose(hull_values(points, views, k, 4), expected, atol=1e-6)


def test_the_coarse_to_fine_loose_hull_is_the_full_grid(views: list[SilhouetteView]) -> None:
    lo = np.array([-0.6, -0.7, 0.0])
    shape = (30, 30, 40)
    full = inside_grid(views, lo, shape, 0.04, 3, 4, levels=1)
    fast = inside_grid(views, lo, shape, 0.04, 3, 4, levels=3)
    assert full.sum() > 1000
    assert (full != fast).sum() == 0


def test_the_sampled_transfer_check_sees_noise_and_not_a_picture() -> None:
    rng = np.random.default_rng(3)
    noise = rng.integers(0, 256, size=(240, 320, 3), dtype=np.uint8)
    picture = np.zeros((240, 320, 3), np.uint8)
    picture[60:180, 80:240] = (200, 120, 40)
    picture = (picture + rng.normal(0, 2, picture.shape)).clip(0, 255).astype(np.uint8)
    for image in (noise, picture):
        assert abs(sampled_garbled_fraction(image, 8) - garbled_fraction(image)) < 0.02
    assert sampled_garbled_fraction(noise, 8) > 0.5 > 0.001 > sampled_garbled_fraction(picture, 8)


def test_a_window_camera_projects_like_its_camera_shifted(cameras: list[CameraCalib]) -> None:
    cam = cameras[3]
    window = (slice(20, 100), slice(30, 130))
    inner = window_camera(cam, window)
    points = _points(500, seed=4)
    uv, _, _ = cam.project(points)
    uv_w, _, _ = inner.project(points)
    np.testing.assert_allclose(uv_w, uv - (30, 20), atol=1e-3)
    assert inner.shape == (80, 100)


def test_marching_cubes_closes_the_sphere_hull_at_its_radius(views: list[SilhouetteView]) -> None:
    hull = visual_hull(views, VolumeBox(), HullParams(voxel_size=0.02, levels=3))
    vertices, faces, _ = marching_mesh(hull)
    assert is_watertight(faces) and mesh_volume(vertices, faces) > 0
    radius = np.linalg.norm(vertices - CENTER, axis=1)
    # a hull of 12 discs is a little larger than the sphere, never smaller
    assert abs(np.median(radius) - RADIUS) < 0.02
    assert radius.min() > RADIUS - 0.02


@pytest.mark.parametrize("image_format", ["png", "npy"])
@pytest.mark.parametrize("channels", [3, 1])
def test_the_capture_formats_round_trip_losslessly(
    tmp_path: Path, image_format: str, channels: int
) -> None:
    rng = np.random.default_rng(5)
    shape = (68, 128, 3) if channels == 3 else (68, 128)
    image = rng.integers(0, 256, size=shape, dtype=np.uint8)
    path = tmp_path / f"cam00.{image_format}"
    path.write_bytes(encode_image(image, image_format))  # type: ignore[arg-type]
    back = read_image(path)
    assert back.dtype == np.uint8 and back.shape == image.shape
    assert np.array_equal(back, image)


def test_the_shadow_mask_on_its_box_is_the_whole_images(cameras: list[CameraCalib]) -> None:
    from stc_service.reconstruction.coarse_to_fine import shadow_allowed_near_cells
    from stc_service.reconstruction.shadow import FloorShadow, FloorShadowParams, shadow_allowed

    rng = np.random.default_rng(6)
    grid = np.zeros((40, 40), bool)
    grid[10:25, 12:30] = True
    shadow = FloorShadow(
        corner=np.array([-0.4, -0.4]),
        cell=0.02,
        shadow=grid,
        ratio=np.where(grid, rng.uniform(0.5, 0.8, grid.shape), 1.0).astype(np.float32),
        darkest=0.5,
    )
    params = FloorShadowParams()
    for cam in cameras[:4]:
        plate = rng.integers(60, 200, size=(HEIGHT, WIDTH, 3), dtype=np.uint8)
        image = (plate * rng.uniform(0.4, 1.05, size=(HEIGHT, WIDTH, 1))).astype(np.uint8)
        full = shadow_allowed(cam, image, plate, shadow, params)
        boxed = shadow_allowed_near_cells(cam, image, plate, shadow, params)
        assert full is not None and boxed is not None and full.any()
        assert np.array_equal(full, boxed)
