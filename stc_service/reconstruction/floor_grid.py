"""The floor-shadow vote's grid: its pixels in each view kept per rig, the plates' colours
there kept per take.

The vote (``shadow.floor_shadow``) samples every view at the floor cells around the
volume. The grid hangs from the rig's volume box and the vote's parameters, so which
cells a camera sees and at which pixels is the same on every frame: it is computed once
per camera and grid and kept, bounded in bytes, by the mechanism that keeps the hull's
grids (``lattice.KeptByKey``; a camera known by its values, ``lattice.camera_key``). The
clean plates are the take's: their blurred colours at those pixels are computed once per
plate and kept while the plate lives (``plates.derived_once``: held weakly, made again
when a sample of its pixels changes). Both are the values the vote computed every frame
before, from the same arrays by the same operations, so the vote is the same bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from stc_service.reconstruction.calib import CameraCalib
from stc_service.reconstruction.hull import VolumeBox
from stc_service.reconstruction.lattice import (
    KeptByKey,
    Lattice,
    camera_key,
    float32_centres,
)
from stc_service.reconstruction.plates import derived_once
from stc_service.reconstruction.silhouette import as_rgb_float

MAX_KEPT_BYTES = 64 * 2**20
"""Floor pixels kept at most (per process): sim-50's coarse level takes about 37 MB (the
plates' colours at them, held with the plates by ``plates.py``, about 43 MB more)."""


@dataclass(frozen=True)
class FloorPixels:
    """The floor cells one view sees and the pixels nearest to their centres.

    cells : (n,) int32, positions of the seen cells in the grid (C order), increasing
    pixels : (n,) int32 or int64, their nearest pixels as ``row * width + col``
    seen : (grid cells,) bool, True at ``cells`` (the views' counts summed without a scatter)
    """

    cells: np.ndarray
    pixels: np.ndarray
    seen: np.ndarray

    @property
    def nbytes(self) -> int:
        return self.cells.nbytes + self.pixels.nbytes + self.seen.nbytes


_KEPT: KeptByKey[FloorPixels] = KeptByKey(MAX_KEPT_BYTES)


def floor_lattice(volume: VolumeBox, margin: float, cell: float) -> Lattice:
    """The floor cells within ``margin`` metres of the volume's footprint, one layer at
    z = 0 (the lattice's corner half a cell below the floor, so its centres lie on it)."""
    lo = np.asarray(volume.lo[:2], float) - margin
    hi = np.asarray(volume.hi[:2], float) + margin
    n = np.maximum(np.ceil((hi - lo) / cell).astype(int), 1)
    return Lattice.of(np.array([lo[0], lo[1], -0.5 * cell]), cell, (int(n[0]), int(n[1]), 1))


def floor_points(lattice: Lattice) -> np.ndarray:
    """Every centre of a :func:`floor_lattice`, C order: (nx * ny, 3) float32, z = 0,
    read-only (made once for every camera: ``lattice.float32_centres``)."""
    return float32_centres(lattice)


def floor_pixels(cam: CameraCalib, lattice: Lattice, image_shape: tuple[int, ...]) -> FloorPixels:
    """The cells of ``lattice`` that ``cam`` sees (``CameraCalib.project``'s valid) and
    their nearest pixels in an image of ``image_shape`` (clipped to it); kept across calls."""
    h, w = image_shape[:2]
    key = (camera_key(cam), lattice, h, w)
    found = _KEPT.get(key)
    if found is not None:
        return found
    uv, _, valid = cam.project(floor_points(lattice))
    cells = np.flatnonzero(valid)
    col = np.clip(np.rint(uv[cells, 0]).astype(np.intp), 0, w - 1)
    row = np.clip(np.rint(uv[cells, 1]).astype(np.intp), 0, h - 1)
    index_type = np.int32 if h * w <= np.iinfo(np.int32).max else np.int64
    out = FloorPixels(cells.astype(np.int32), (row * w + col).astype(index_type), valid)
    for array in (out.cells, out.pixels, out.seen):
        array.flags.writeable = False
    _KEPT.put(key, out)
    return out


def blurred(image: np.ndarray, sigma: float) -> np.ndarray:
    """(H, W[, 3]) uint8 -> (H, W, 3) float32, Gaussian-blurred by ``sigma`` pixels (> 0)."""
    img = as_rgb_float(image)
    return cv2.GaussianBlur(img, (0, 0), sigma) if sigma > 0 else img


def sampled(image: np.ndarray, pixels: np.ndarray, sigma: float) -> np.ndarray:
    """The blurred colours of ``image`` at flat ``pixels`` (n,): (n, 3) float32."""
    return np.take(blurred(image, sigma).reshape(-1, 3), pixels, 0)


def plate_at(
    plate: np.ndarray,
    cam: CameraCalib,
    lattice: Lattice,
    image_shape: tuple[int, ...],
    sigma: float,
) -> np.ndarray:
    """The plate's blurred colours at ``floor_pixels(cam, lattice, image_shape)``: (n, 3)
    float32, read-only, kept while ``plate`` lives unchanged (for this camera and grid)."""
    seen = floor_pixels(cam, lattice, image_shape)
    tag = ("floor-shadow", camera_key(cam), lattice, tuple(image_shape[:2]), sigma)
    return derived_once(plate, tag, lambda p: sampled(p, seen.pixels, sigma))


def forget_floor_pixels() -> None:
    """Drop every kept floor projection (tests; a process that changes rigs need not)."""
    _KEPT.clear()


def kept_floor_pixels() -> int:
    """How many floor projections are kept (tests)."""
    return len(_KEPT.entries)
