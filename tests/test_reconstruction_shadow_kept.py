"""The floor-shadow vote's kept values (``floor_grid.py``) against fresh ones: the floor
grid's pixels kept per camera, the plates' colours there kept per plate, and the vote
from them; a moved camera or a changed plate is not served what was kept for the old."""

from __future__ import annotations

import gc
from dataclasses import replace

import numpy as np
import pytest

from stc_service.reconstruction.calib import CameraCalib
from stc_service.reconstruction.floor_grid import (
    FloorPixels,
    floor_lattice,
    floor_pixels,
    floor_points,
    forget_floor_pixels,
    kept_floor_pixels,
    plate_at,
    sampled,
)
from stc_service.reconstruction.hull import VolumeBox
from stc_service.reconstruction.lattice import KeptByKey
from stc_service.reconstruction.plates import kept_count
from stc_service.reconstruction.shadow import FloorShadow, FloorShadowParams, floor_shadow
from tests.test_reconstruction_fast import _cameras

VOLUME = VolumeBox((-0.5, -0.5, 0.0), (0.5, 0.5, 2.0))
PARAMS = FloorShadowParams(margin=0.6)
SHADOW_CENTRE, SHADOW_RADIUS, SHADOW_RATIO = np.array([0.1, -0.05]), 0.35, 0.6


def _fresh_pixels(cam: CameraCalib, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The seen cells and their nearest pixels, from the projection itself."""
    uv, _, valid = cam.project(points)
    cells = np.flatnonzero(valid)
    col = np.clip(np.rint(uv[cells, 0]).astype(int), 0, cam.width - 1)
    row = np.clip(np.rint(uv[cells, 1]).astype(int), 0, cam.height - 1)
    return cells, row * cam.width + col


def _frame(
    cams: list[CameraCalib], seed: int
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Textured plates, and images of them (sensor noise) with a disc of the floor in a
    shadow of ``SHADOW_RATIO`` (its points splatted densely into each view)."""
    rng = np.random.default_rng(seed)
    r = np.sqrt(rng.random(200_000)) * SHADOW_RADIUS
    a = rng.random(200_000) * 2 * np.pi
    disc = np.column_stack(
        [SHADOW_CENTRE[0] + r * np.cos(a), SHADOW_CENTRE[1] + r * np.sin(a), np.zeros_like(r)]
    ).astype(np.float32)
    plates, images = {}, {}
    for cam in cams:
        plate = rng.integers(110, 200, size=(cam.height, cam.width, 3)).astype(np.float64)
        factor = np.ones((cam.height, cam.width))
        uv, _, valid = cam.project(disc)
        col = np.rint(uv[valid, 0]).astype(int).clip(0, cam.width - 1)
        row = np.rint(uv[valid, 1]).astype(int).clip(0, cam.height - 1)
        factor[row, col] = SHADOW_RATIO
        noisy = plate * factor[..., None] + rng.normal(0.0, 1.5, plate.shape)
        plates[cam.id] = plate.astype(np.uint8)
        images[cam.id] = np.clip(np.rint(noisy), 0, 255).astype(np.uint8)
    return images, plates


def _same(a: FloorShadow, b: FloorShadow) -> bool:
    return (
        np.array_equal(a.corner, b.corner)
        and np.array_equal(a.shadow, b.shadow)
        and np.array_equal(a.ratio, b.ratio)
        and a.darkest == b.darkest
    )


@pytest.fixture(scope="module")
def cams() -> list[CameraCalib]:
    return _cameras(12)


def test_kept_floor_pixels_are_the_fresh_projections(cams: list[CameraCalib]) -> None:
    forget_floor_pixels()
    lattice = floor_lattice(VOLUME, PARAMS.margin, PARAMS.cell)
    points = floor_points(lattice)
    assert np.all(points[:, 2] == 0.0) and len(points) == lattice.count
    for cam in cams:
        kept = floor_pixels(cam, lattice, (cam.height, cam.width))
        cells, pixels = _fresh_pixels(cam, points)
        assert 0 < len(cells) < lattice.count  # every view sees part of the grid, none all
        assert np.array_equal(kept.cells, cells) and np.array_equal(kept.pixels, pixels)
        assert np.array_equal(np.flatnonzero(kept.seen), cells)
    assert kept_floor_pixels() == len(cams)
    # a fresh calibration with the same values finds them; a moved camera does not
    cam = cams[3]
    again = CameraCalib(
        cam.id, cam.K.copy(), cam.dist.copy(), cam.R.copy(), cam.t.copy(), cam.width, cam.height
    )
    kept = floor_pixels(cam, lattice, (cam.height, cam.width))
    assert floor_pixels(again, lattice, (cam.height, cam.width)) is kept
    moved = replace(cam, t=cam.t + np.array([0.05, 0.0, 0.0]))
    other = floor_pixels(moved, lattice, (cam.height, cam.width))
    cells, pixels = _fresh_pixels(moved, points)
    assert np.array_equal(other.cells, cells) and np.array_equal(other.pixels, pixels)
    assert not (
        np.array_equal(other.cells, kept.cells) and np.array_equal(other.pixels, kept.pixels)
    )


def test_the_vote_from_kept_values_is_the_fresh_vote(cams: list[CameraCalib]) -> None:
    images, plates = _frame(cams, seed=5)
    forget_floor_pixels()
    first = floor_shadow(images, plates, cams, VOLUME, params=PARAMS)
    # the shadow is found: the disc's cells (to within a view's pixel on the floor), at its
    # ratio
    nx, ny = first.shadow.shape
    centres = first.corner + np.indices((nx, ny)).reshape(2, -1).T * first.cell
    off_centre = np.linalg.norm(centres - SHADOW_CENTRE, axis=1).reshape(nx, ny)
    assert first.shadow[off_centre < SHADOW_RADIUS - 0.05].all()
    assert not first.shadow[off_centre > SHADOW_RADIUS + 0.1].any()
    assert abs(float(np.median(first.ratio[first.shadow])) - SHADOW_RATIO) < 0.03
    before = kept_count()
    again = floor_shadow(images, plates, cams, VOLUME, params=PARAMS, threads=2)
    assert _same(again, first)
    assert kept_count() == before  # nothing new made for the second frame
    # plates changed in place are sampled anew: the vote equals one on fresh copies
    for cam in cams[::2]:
        plate = plates[cam.id]
        plate[:] = (plate * 0.8).astype(np.uint8)
    changed = floor_shadow(images, plates, cams, VOLUME, params=PARAMS)
    copies = {cam_id: plate.copy() for cam_id, plate in plates.items()}
    forget_floor_pixels()
    fresh = floor_shadow(images, copies, cams, VOLUME, params=PARAMS)
    assert _same(changed, fresh) and not _same(changed, first)


def test_a_plates_colours_are_kept_with_the_plate(cams: list[CameraCalib]) -> None:
    cam = cams[0]
    lattice = floor_lattice(VOLUME, PARAMS.margin, PARAMS.cell)
    shape = (cam.height, cam.width)
    plate = np.random.default_rng(6).integers(0, 255, size=(*shape, 3), dtype=np.uint8)
    before = kept_count()
    seen = floor_pixels(cam, lattice, shape)
    colours = plate_at(plate, cam, lattice, shape, 1.0)
    assert np.array_equal(colours, sampled(plate, seen.pixels, 1.0))
    assert not colours.flags.writeable
    assert plate_at(plate, cam, lattice, shape, 1.0) is colours
    moved = replace(cam, t=cam.t + np.array([0.0, 0.05, 0.0]))
    elsewhere = plate_at(plate, moved, lattice, shape, 1.0)
    assert np.array_equal(
        elsewhere, sampled(plate, floor_pixels(moved, lattice, shape).pixels, 1.0)
    )
    assert kept_count() == before + 2
    del plate, colours, elsewhere
    gc.collect()
    assert kept_count() == before  # a plate let go takes its colours with it


def test_kept_values_stay_within_their_bytes() -> None:
    def entry(n: int) -> FloorPixels:
        return FloorPixels(
            np.arange(n, dtype=np.int32), np.arange(n, dtype=np.int32), np.ones(n, bool)
        )

    kept: KeptByKey[FloorPixels] = KeptByKey(max_bytes=2500)
    for key in ("a", "b", "c"):
        kept.put(key, entry(100))  # 900 bytes each
    assert kept.get("a") is None and kept.get("b") is not None and kept.bytes == 1800
    kept.put("d", entry(100))  # "c" is now the least recently used
    assert kept.get("c") is None and kept.get("b") is not None and kept.get("d") is not None
    kept.put("big", entry(1000))  # larger than the whole budget: not kept
    assert kept.get("big") is None and kept.bytes <= 2500
