"""What the fast path keeps across frames against what it computed each frame: the hull
field on a fixed grid from kept projections, the inside decided from the silhouettes'
sides alone, and the clean plates' coarse level made once per plate."""

from __future__ import annotations

import gc

import numpy as np
import pytest

from stc_service.reconstruction.calib import CameraCalib
from stc_service.reconstruction.coarse_to_fine import shrink
from stc_service.reconstruction.hull import (
    SilhouetteView,
    hull_values,
    inside_grid,
    lattice_inside,
    lattice_values,
)
from stc_service.reconstruction.lattice import (
    Lattice,
    float32_centres,
    forget_projections,
    projected,
)
from stc_service.reconstruction.plates import derived_once, kept_count
from stc_service.reconstruction.silhouette import signed_distance
from tests.test_reconstruction_fast import _cameras, _sphere_mask, _windowed

# reaches well past the cameras' fields of view, so some views miss some centres
LATTICE = Lattice((-2.0, -2.0, -0.4), 0.08, (50, 50, 30))


@pytest.fixture(scope="module")
def views() -> list[SilhouetteView]:
    """12 views of a ball, every other one on a window of its image."""
    out = []
    for k, cam in enumerate(_cameras(12)):
        view = SilhouetteView(cam, signed_distance(_sphere_mask(cam)))
        out.append(_windowed(view, margin=5) if k % 2 else view)
    return out


def _centres(lattice: Lattice) -> np.ndarray:
    return lattice.centres(np.indices(lattice.shape).reshape(3, -1).T)


def test_the_field_from_kept_projections_is_the_field_at_the_points(
    views: list[SilhouetteView],
) -> None:
    forget_projections()
    centres = _centres(LATTICE)
    unseen = sum(int((~projected(v.camera, LATTICE).valid).sum()) for v in views)
    assert unseen > 10_000  # the gathers and scatters of views that miss points run too
    rng = np.random.default_rng(3)
    subset = rng.choice(LATTICE.count, size=7000, replace=False)
    for k, least in ((0, 4), (1, 4), (3, 4), (7, 8)):
        expected = hull_values(centres, views, k, least)
        assert (expected > 0).sum() > 150 and (expected <= 0).sum() > 150
        assert np.array_equal(lattice_values(LATTICE, None, views, k, least), expected)
        assert np.array_equal(lattice_values(LATTICE, subset, views, k, least), expected[subset])
        assert np.array_equal(
            lattice_values(LATTICE, subset, views, k, least, threads=3), expected[subset]
        )
        inside = lattice_inside(LATTICE, subset, views, k, least)
        assert np.array_equal(inside, expected[subset] > 0)
        assert np.array_equal(lattice_inside(LATTICE, None, views, k, least), expected > 0)


def test_the_grids_inside_is_the_sign_of_the_field_at_every_level(
    views: list[SilhouetteView],
) -> None:
    lo = np.array([-0.6, -0.7, 0.0])
    shape = (30, 30, 40)
    centres = Lattice.of(lo, 0.04, shape)
    expected = (hull_values(_centres(centres), views, 3, 4) > 0).reshape(shape)
    assert expected.sum() > 1000
    for levels in (1, 2, 3):
        assert np.array_equal(inside_grid(views, lo, shape, 0.04, 3, 4, levels=levels), expected)


def test_a_new_calibration_of_the_same_camera_finds_its_projections() -> None:
    forget_projections()
    cam = _cameras(3)[1]
    again = CameraCalib(
        cam.id, cam.K.copy(), cam.dist.copy(), cam.R.copy(), cam.t.copy(), cam.width, cam.height
    )
    first = projected(cam, LATTICE)
    assert projected(again, LATTICE) is first
    moved = CameraCalib(cam.id, cam.K, cam.dist, cam.R, cam.t + 0.01, cam.width, cam.height)
    other = projected(moved, LATTICE)
    assert other is not first and not np.array_equal(other.u, first.u)
    # a grid asked for its sides only keeps no depths, and is made again when they are asked
    sides = projected(cam, Lattice((0.0, 0.0, 0.0), 0.2, (4, 4, 4)), need_depth=False)
    assert sides.depth is None
    assert projected(cam, Lattice((0.0, 0.0, 0.0), 0.2, (4, 4, 4))).depth is not None


def test_a_plates_coarse_level_is_made_once_and_again_when_the_plate_changes() -> None:
    rng = np.random.default_rng(4)
    plate = rng.integers(0, 255, size=(272, 512, 3), dtype=np.uint8)
    before = kept_count()
    first = derived_once(plate, 4, lambda p: shrink(p, 4))
    assert np.array_equal(first, shrink(plate, 4)) and not first.flags.writeable
    assert derived_once(plate, 4, lambda p: shrink(p, 4)) is first
    assert derived_once(plate, 2, lambda p: shrink(p, 2)).shape == (136, 256, 3)
    plate[::61, ::67] //= 2  # overwritten in place: its sampled pixels differ
    redone = derived_once(plate, 4, lambda p: shrink(p, 4))
    assert redone is not first and np.array_equal(redone, shrink(plate, 4))
    assert kept_count() == before + 2
    del plate, first, redone
    gc.collect()
    assert kept_count() == before  # a plate let go takes its entries with it


def test_a_lattices_centres_are_made_once_for_every_camera() -> None:
    grid = Lattice.of(np.array([-1.0, -0.5, 0.0]), 0.04, (30, 20, 70))
    every = np.column_stack(np.unravel_index(np.arange(grid.count), grid.shape))
    centres = float32_centres(grid)
    assert centres.dtype == np.float32 and centres.shape == (grid.count, 3)
    assert np.array_equal(centres, grid.centres(every).astype(np.float32))
    assert float32_centres(grid) is centres
    forget_projections()
    assert float32_centres(grid) is not centres
