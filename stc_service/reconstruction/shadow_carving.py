"""Carving with the person's shadow: the key light is a view the floor records.

Where nothing in the images tells the person from the backdrop (a suit of the green
screen's own green: the colour-informed step then keeps every point no view can rule out,
39 % extra pixels in the median view), the floor still shows the person's shadow: a floor
cell in shadow is one whose ray towards the light meets the body, a *lit* cell one whose
ray meets nothing. The light is not in the rig's calibration, so its direction is found
from the frame: the direction along which the hull's points fall onto the floor's shadow
cells best (intersection over union of the cells). A hull point whose shadow along that
direction falls on a floor cell that every view sees lit (and its neighbours, ``erode_cells``)
stands where the light passes: it is not the person, and every view's silhouette loses
the pixels only such points explain.

One light only (the one whose shadow the floor vote finds, ``shadow.floor_shadow``); the
slack in front of or behind the body along that light's rays casts its shadow into the
body's own and stays. Pure functions on arrays, no I/O.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Annotated

import cv2
import numpy as np
import pydantic.dataclasses
from pydantic import Field, NonNegativeInt, PositiveFloat, PositiveInt
from scipy import ndimage

from stc_service.reconstruction.calib import CameraCalib
from stc_service.reconstruction.errors import ReconstructionError
from stc_service.reconstruction.fill import hull_projection
from stc_service.reconstruction.floor_grid import floor_lattice, floor_pixels, plate_at, sampled
from stc_service.reconstruction.hull import HullParams, SilhouetteView, VolumeBox, visual_hull
from stc_service.reconstruction.shadow import FloorShadow, FloorShadowParams
from stc_service.reconstruction.silhouette import signed_distance


@pydantic.dataclasses.dataclass(frozen=True)
class ShadowCarvingParams:
    """Carving with the key light's shadow.

    voxel_size : the hull carved, metres (its points are what is tested)
    lit_min_votes : a floor cell is lit when at least this many views see it as the plate
        shows it (``FloorShadowParams.lit_threshold``) ...
    lit_fraction : ... and they are at least this fraction of the views seeing it
    erode_cells : a point is carved only when its shadow's cell and the cells within this
        many of it are lit: the tip of a raised hand casts a shadow too thin for the floor
        vote, 1.6 m from the feet (green-screen/saturated, forced on: 1 carved 25 of its
        points, 3 six, at 2.0-2.07 m; docs/appearance.md, eighth round)
    azimuth_step_deg, elevation_step_deg : the grid the light's direction is searched on
    min_elevation_deg, max_elevation_deg : the elevations searched
    min_overlap : the found direction's shadow must overlap the floor's shadow cells by at
        least this intersection over union (green-screen/backdrop: 0.52), else no light is
        taken as found and nothing is carved
    search_points : at most this many hull points (evenly strided) cast the searched shadow
    dilate_px : a view keeps its pixels within this many pixels of the carved hull's
        projection (the hull is sampled on voxels, the outline on pixels)
    min_views : with fewer views nothing is carved
    """

    voxel_size: PositiveFloat = 0.02
    lit_min_votes: PositiveInt = 3
    lit_fraction: Annotated[float, Field(gt=0, le=1)] = 0.75
    erode_cells: NonNegativeInt = 3
    azimuth_step_deg: PositiveFloat = 3.0
    elevation_step_deg: PositiveFloat = 3.0
    min_elevation_deg: Annotated[float, Field(gt=0, lt=90)] = 15.0
    max_elevation_deg: Annotated[float, Field(gt=0, lt=90)] = 87.0
    min_overlap: Annotated[float, Field(ge=0, le=1)] = 0.3
    search_points: PositiveInt = 4000
    dilate_px: NonNegativeInt = 1
    min_views: PositiveInt = 16


@dataclass(frozen=True)
class ShadowCarving:
    """What the carving did.

    masks : camera id -> (H, W) bool, the silhouettes (unchanged where nothing was carved)
    direction : (3,) float, unit vector towards the light found; None when none was
    overlap : the found direction's shadow against the floor's, intersection over union
    carved : hull points carved, of ``points``
    """

    masks: dict[str, np.ndarray]
    direction: np.ndarray | None
    overlap: float
    carved: int
    points: int


def lit_cells(
    images: Mapping[str, np.ndarray],
    plates: Mapping[str, np.ndarray],
    cameras: Sequence[CameraCalib],
    volume: VolumeBox,
    scales: Mapping[str, float],
    shadow: FloorShadow,
    shadow_params: FloorShadowParams,
    params: ShadowCarvingParams,
) -> np.ndarray:
    """The floor cells (the vote's grid) that the views see lit: (nx, ny) bool.

    A view sees a cell lit where its colour there is within the vote's ``lit_threshold``
    (times its noise scale) of the plate's; a cell is lit when enough views say so and few
    see anything else there, and it is not one of the shadow's cells.
    """
    lattice = floor_lattice(volume, shadow_params.margin, shadow_params.cell)
    lit = np.zeros(lattice.count, np.int32)
    other = np.zeros(lattice.count, np.int32)
    sigma = shadow_params.blur_sigma_px
    for cam in cameras:
        image = images[cam.id]
        pixels = floor_pixels(cam, lattice, image.shape)
        colour = sampled(image, pixels.pixels, sigma)
        plate = plate_at(plates[cam.id], cam, lattice, image.shape, sigma)
        distance = np.linalg.norm(colour - plate, axis=1)
        is_lit = distance < shadow_params.lit_threshold * scales.get(cam.id, 1.0)
        lit[pixels.cells[is_lit]] += 1
        other[pixels.cells[~is_lit]] += 1
    enough = (lit >= params.lit_min_votes) & (lit >= params.lit_fraction * (lit + other))
    return enough.reshape(shadow.shadow.shape) & ~shadow.shadow


def shadow_cells_of(
    points: np.ndarray, direction: np.ndarray, shadow: FloorShadow
) -> tuple[np.ndarray, np.ndarray]:
    """Where the points' shadows along ``direction`` (towards the light) fall on the grid.

    points : (N, 3) float -> (N, 2) int cell indices, (N,) bool on the grid
    """
    along = direction[:2] / direction[2]
    xy = points[:, :2] - points[:, 2:3] * along[None, :]
    cells = np.rint((xy - shadow.corner) / shadow.cell).astype(np.intp)
    nx, ny = shadow.shadow.shape
    on = (cells[:, 0] >= 0) & (cells[:, 0] < nx) & (cells[:, 1] >= 0) & (cells[:, 1] < ny)
    return cells, on


def _direction(azimuth: float, elevation: float) -> np.ndarray:
    return np.array(
        [
            np.cos(elevation) * np.cos(azimuth),
            np.cos(elevation) * np.sin(azimuth),
            np.sin(elevation),
        ]
    )


def light_direction(
    points: np.ndarray, shadow: FloorShadow, params: ShadowCarvingParams
) -> tuple[np.ndarray, float]:
    """The direction towards the light whose shadow of ``points`` best covers the floor's
    shadow cells: (3,) unit vector and its intersection over union with them.

    points : (N, 3) float, the hull's inside points (strided to ``search_points``)
    """
    stride = max(1, int(np.ceil(len(points) / params.search_points)))
    sample = points[::stride]
    flat_shadow = shadow.shadow.ravel()
    total = int(flat_shadow.sum())
    ny = shadow.shadow.shape[1]
    best, best_direction = -1.0, _direction(0.0, np.pi / 2 - 1e-3)
    azimuths = np.radians(np.arange(0.0, 360.0, params.azimuth_step_deg))
    elevations = np.radians(
        np.arange(
            params.min_elevation_deg, params.max_elevation_deg + 1e-9, params.elevation_step_deg
        )
    )
    for azimuth in azimuths:
        for elevation in elevations:
            direction = _direction(azimuth, elevation)
            cells, on = shadow_cells_of(sample, direction, shadow)
            cast = np.unique(cells[on, 0] * ny + cells[on, 1])
            common = int(flat_shadow[cast].sum())
            overlap = common / max(len(cast) + total - common, 1)
            if overlap > best:
                best, best_direction = overlap, direction
    return best_direction, best


def in_the_light(
    points: np.ndarray,
    direction: np.ndarray,
    lit: np.ndarray,
    shadow: FloorShadow,
    erode_cells: int = 1,
) -> np.ndarray:
    """Which points stand where the light passes: (N,) bool.

    points : (N, 3) float; direction : (3,) towards the light
    lit : (nx, ny) bool, the floor cells seen lit (:func:`lit_cells`)
    erode_cells : the point's shadow cell and every cell within this many of it must be lit
    """
    if erode_cells > 0:
        lit = ndimage.binary_erosion(lit, iterations=erode_cells, border_value=1)
    cells, on = shadow_cells_of(points, direction, shadow)
    out = np.zeros(len(points), bool)
    out[on] = lit[cells[on, 0], cells[on, 1]]
    return out


def shadow_carved(
    images: Mapping[str, np.ndarray],
    plates: Mapping[str, np.ndarray],
    masks: Mapping[str, np.ndarray],
    cameras: Sequence[CameraCalib],
    volume: VolumeBox,
    scales: Mapping[str, float],
    shadow: FloorShadow,
    shadow_params: FloorShadowParams,
    params: ShadowCarvingParams,
) -> ShadowCarving:
    """The silhouettes less what only points standing in the key light's path explain.

    images, plates : camera id -> (H, W, 3) uint8
    masks : camera id -> (H, W) bool, the silhouettes
    cameras : the cameras of ``masks``
    scales : camera id -> noise factor (``silhouette.noise_scale``)
    shadow : the floor vote of this frame (``shadow.floor_shadow``)
    returns : :class:`ShadowCarving` (the masks unchanged with too few views, no shadow,
        no hull or no light found)
    """
    cameras = [cam for cam in cameras if cam.id in masks]
    unchanged = ShadowCarving(dict(masks), None, 0.0, 0, 0)
    if len(cameras) < params.min_views or shadow.cell_count == 0:
        return unchanged
    views = [SilhouetteView(cam, signed_distance(masks[cam.id])) for cam in cameras]
    try:
        hull = visual_hull(views, volume, HullParams(voxel_size=params.voxel_size, levels=3))
    except ReconstructionError:
        return unchanged
    index = np.argwhere(hull.inside())
    points = hull.centres(index)
    if len(points) == 0:
        return unchanged
    direction, overlap = light_direction(points, shadow, params)
    if overlap < params.min_overlap:
        return replace(unchanged, overlap=overlap, points=len(points))
    lit = lit_cells(images, plates, cameras, volume, scales, shadow, shadow_params, params)
    carved = in_the_light(points, direction, lit, shadow, params.erode_cells)
    if not carved.any():
        return ShadowCarving(dict(masks), direction, overlap, 0, len(points))
    kept_values = hull.values.copy()
    kept_values[tuple(index[carved].T)] = -1.0
    kept = replace(hull, values=kept_values)
    carved_values = np.full_like(hull.values, -1.0)
    carved_values[tuple(index[carved].T)] = 1.0
    carved_field = replace(hull, values=carved_values)
    kernel = None
    if params.dilate_px > 0:
        r = params.dilate_px
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    out: dict[str, np.ndarray] = dict(masks)
    for cam in cameras:
        # only the pixels the carved points explain and the kept ones do not are dropped
        # (the hull's own disagreements with a view are left as they were)
        explained = hull_projection(kept, cam)
        if kernel is not None:
            explained = np.asarray(cv2.dilate(explained.astype(np.uint8), kernel)).astype(bool)
        dropped = masks[cam.id] & hull_projection(carved_field, cam) & ~explained
        if dropped.any():
            out[cam.id] = masks[cam.id] & ~dropped
    return ShadowCarving(out, direction, overlap, int(carved.sum()), len(points))
