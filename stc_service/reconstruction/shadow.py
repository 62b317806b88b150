"""Where a darker pixel may be the person's shadow: on the floor, seen so by every view.

A shadow lies on the floor (z = 0, which the rig's world frame puts there) and the body
stands above it. A floor point in shadow therefore looks darker than the clean plate, by
*the same brightness ratio*, in every view that sees it unoccluded; a garment of the floor's
hue in front of a floor point darkens it only in the views where the garment is in front
of it, while the others see the lit floor. So, on a grid of floor cells around the volume,
every view votes on every cell it sees: *lit* (the image matches the plate), *shadow*
(darker by a ratio with little chroma change) or *other* (something in front of it). A
cell is a shadow when enough views vote shadow, few vote lit, and the shadow votes agree on
the ratio. Only pixels whose floor point is such a cell, with the cell's ratio, may be
explained as a shadow by the silhouette's colour model; a darker pixel anywhere else (a
dark patch of clothing against the backdrop, a self-shadow on the body) is foreground.

Walls are not handled: the rig knows no wall geometry (a shadow on a wall behind the
person stays foreground in the views that see it, and the hull's tolerance of missed
views does not remove it; keep lights high enough that shadows fall on the floor).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Annotated

import cv2
import numpy as np
import pydantic.dataclasses
from pydantic import Field, NonNegativeFloat, PositiveFloat
from scipy import ndimage

from stc_service.reconstruction.calib import CameraCalib
from stc_service.reconstruction.errors import ReconstructionError
from stc_service.reconstruction.fill import hull_projection
from stc_service.reconstruction.floor_grid import (
    FloorPixels,
    blurred,
    floor_lattice,
    floor_pixels,
    plate_at,
    sampled,
)
from stc_service.reconstruction.hull import (
    HullParams,
    SilhouetteView,
    VolumeBox,
    VoxelField,
    visual_hull,
)
from stc_service.reconstruction.parallel import iter_ordered
from stc_service.reconstruction.silhouette import channel_dot


@pydantic.dataclasses.dataclass(frozen=True)
class FloorShadowParams:
    """The floor-shadow vote.

    cell : floor grid spacing, metres, > 0
    margin : how far around the volume's footprint shadows are looked for, metres
    blur_sigma_px : blur of image and plate before sampling (divides the noise)
    lit_threshold : colour distance (grey levels, at the default noise) under which a view
        sees the cell as the plate shows it
    chroma_threshold : chroma distortion a shadow vote may have, grey levels
    min_ratio : darkest brightness ratio a shadow vote may have
    max_ratio : a shadow must be at least this much darker than the plate
    min_votes : shadow votes a cell needs
    min_vote_fraction : ... and as a fraction of the views that see it
    max_lit_fraction : at most this fraction of the lit + shadow votes may be lit
    ratio_tolerance : a pixel may be a shadow only within this of its cell's ratio
    own_ratio_slack : a pixel's own (unblurred) ratio may be this much darker than its
        cell's allows (its sensor noise) and still be a shadow; None = no such limit
    close_cells : the shadow map is closed by this many cells: next to the feet most views
        see a leg in front of the floor, so too few views vote there
    min_views : with fewer usable views the vote is too thin (an 8-camera rig at 1/8
        scale lost its shadows to it) and the colour model alone decides
    body_missed_fraction : the body found by a first pass (a hull whose points may fall
        outside this fraction of the views) is no shadow: a pixel whose ray meets it before
        the floor sees the body, however dark (a black suit in front of the shadow its
        legs cast); None = no first pass
    body_erode_px : the body's projection is shrunk by this many pixels first (its hull
        is a little fatter than the body: the shadow beside a foot must stay a shadow)
    body_voxel_size : voxel of the first-pass hull, metres
    """

    cell: PositiveFloat = 0.02
    margin: NonNegativeFloat = 3.0
    blur_sigma_px: float = 1.0
    lit_threshold: float = 9.0
    chroma_threshold: float = 10.0
    min_ratio: PositiveFloat = 0.2
    max_ratio: Annotated[float, Field(le=1)] = 0.97
    min_votes: int = 3
    min_vote_fraction: float = 0.12
    max_lit_fraction: float = 0.25
    ratio_tolerance: float = 0.12
    own_ratio_slack: float | None = 0.1
    close_cells: int = 2
    min_views: int = 16
    body_missed_fraction: float | None = 0.1
    body_erode_px: int = 2
    body_voxel_size: float = 0.02

    def __post_init__(self) -> None:
        if not self.min_ratio < self.max_ratio:
            raise ValueError(
                f"FloorShadowParams: min_ratio must be below max_ratio, got "
                f"{self.min_ratio} >= {self.max_ratio}"
            )


@dataclass(frozen=True)
class FloorShadow:
    """The person's shadow on the floor grid.

    corner : (2,) float, world x, y of cell (0, 0)'s centre; cell : spacing, metres
    shadow : (nx, ny) bool, the cell is in shadow
    ratio : (nx, ny) float32, the cell's brightness relative to the plate (1 where lit)
    darkest : the umbra's ratio (where every light is blocked), the lowest any shadow pixel
        can have: with distant lights on a flat floor it is the same everywhere, so a
        pixel darker than it (a black shoe standing in its own shadow) is not a shadow
    """

    corner: np.ndarray
    cell: float
    shadow: np.ndarray
    ratio: np.ndarray
    darkest: float = 0.0

    @property
    def cell_count(self) -> int:
        return int(self.shadow.sum())

    @cached_property
    def cells(self) -> tuple[np.ndarray, np.ndarray]:
        """The shadowed cells (N, 2) int grid indices and their centres (N, 3) float32 on the
        floor, found once: every view's shadow mask asks for them, twice."""
        cells = np.argwhere(self.shadow)
        xy = self.corner + cells * self.cell
        return cells, np.column_stack([xy, np.zeros(len(xy))]).astype(np.float32)


def _colour_model(img: np.ndarray, bg: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Brightness ratio, chroma distortion and full distance of (..., 3) colours."""
    ratio = _ratio(img, bg)
    chroma_vec = img - ratio[..., None] * bg
    chroma = np.sqrt(channel_dot(chroma_vec, chroma_vec))
    diff = img - bg
    full = np.sqrt(channel_dot(diff, diff))
    return ratio, chroma, full


def _ratio(img: np.ndarray, bg: np.ndarray) -> np.ndarray:
    """Brightness ratio <I, B> / <B, B> of (..., 3) colours -> (...)."""
    return channel_dot(img, bg) / np.maximum(channel_dot(bg, bg), 1.0)


def floor_shadow(
    images: Mapping[str, np.ndarray],
    plates: Mapping[str, np.ndarray],
    cameras: Sequence[CameraCalib],
    volume: VolumeBox,
    noise_scales: Mapping[str, float] | None = None,
    params: FloorShadowParams | None = None,
    threads: int = 1,
) -> FloorShadow:
    """Vote on the floor cells around the volume (see the module docstring).

    images, plates : camera id -> (H, W[, 3]) uint8, the cameras to use
    noise_scales : camera id -> factor on the thresholds (``silhouette.noise_scale``)
    threads : the views' votes taken on this many threads (``parallel.py``; the same vote)
    """
    params = params or FloorShadowParams()
    # the grid and each view's pixels on it are the rig's, the plates' colours there the
    # take's: both kept across frames (``floor_grid.py``)
    lattice = floor_lattice(volume, params.margin, params.cell)
    n = lattice.shape[:2]
    cells = lattice.count
    seen = np.zeros(cells, np.int32)
    lit = np.zeros(cells, np.int32)
    dark = np.zeros(cells, np.int32)
    ratios: list[np.ndarray] = []
    owners: list[np.ndarray] = []

    def votes(cam: CameraCalib) -> tuple[FloorPixels, np.ndarray, np.ndarray, np.ndarray]:
        """The cells ``cam`` sees, its lit and shadow votes on them, its ratios."""
        s = (noise_scales or {}).get(cam.id, 1.0)
        image = images[cam.id]
        pixels = floor_pixels(cam, lattice, image.shape)
        img = sampled(image, pixels.pixels, params.blur_sigma_px)
        bg = plate_at(plates[cam.id], cam, lattice, image.shape, params.blur_sigma_px)
        ratio, chroma, full = _colour_model(img, bg)
        is_lit = full < params.lit_threshold * s
        is_dark = (
            ~is_lit
            & (ratio >= params.min_ratio)
            & (ratio <= params.max_ratio)
            & (chroma < params.chroma_threshold * s)
        )
        return pixels, is_lit, is_dark, ratio

    voting = [cam for cam in cameras if cam.id in images and cam.id in plates]
    on_grid = np.zeros(cells, bool)
    for pixels, is_lit, is_dark, ratio in iter_ordered(votes, voting, threads):
        # whole-grid adds of the views' votes: half the time of adds at their cells
        seen += pixels.seen
        on_grid[pixels.cells] = is_lit
        lit += on_grid
        on_grid[pixels.cells] = False
        dark[pixels.cells[is_dark]] += 1
        ratios.append(ratio[is_dark].astype(np.float32))
        owners.append(pixels.cells[is_dark])
    shadow = (
        (dark >= params.min_votes)
        & (dark >= params.min_vote_fraction * np.maximum(seen, 1))
        & (lit <= params.max_lit_fraction * (lit + dark))
    )
    ratio_map = np.ones(cells, np.float32)
    if owners and shadow.any():
        owner = np.concatenate(owners)
        value = np.concatenate(ratios)
        keep = shadow[owner]
        owner, value = owner[keep], value[keep]
        order = np.lexsort((value, owner))
        owner, value = owner[order], value[order]
        starts = np.flatnonzero(np.r_[True, owner[1:] != owner[:-1]])
        counts = np.diff(np.r_[starts, len(owner)])
        ratio_map[owner[starts]] = value[starts + counts // 2]  # the median shadow vote
    voted = ratio_map[shadow]
    darkest = float(np.percentile(voted, 5)) if len(voted) else 0.0
    shadow_grid = shadow.reshape(tuple(n))
    ratio_grid = ratio_map.reshape(tuple(n))
    if params.close_cells > 0 and shadow_grid.any():
        closed = ndimage.binary_closing(shadow_grid, iterations=params.close_cells, border_value=0)
        closed |= shadow_grid
        # a cell the closing added takes the ratio of the nearest voted cell
        _, (ix, iy) = ndimage.distance_transform_edt(~shadow_grid, return_indices=True)
        ratio_grid = np.where(closed, ratio_grid[ix, iy], 1.0).astype(np.float32)
        shadow_grid = closed
    return FloorShadow(
        corner=lattice.centres(np.zeros((1, 3), int))[0, :2],
        cell=params.cell,
        shadow=shadow_grid,
        ratio=ratio_grid,
        darkest=darkest,
    )


def shadow_cells_in_view(
    shadow: FloorShadow, cam: CameraCalib
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The shadowed floor cells in front of ``cam``: cells (N, 2) int grid indices, their
    centres' pixels uv (N, 2) float and depths (N,) float; None when it sees none."""
    cells, points = shadow.cells
    if not len(cells):
        return None
    uv, depth, valid = cam.project(points)
    if not valid.any():
        return None
    return cells[valid], uv[valid], depth[valid]


def shadow_allowed(
    cam: CameraCalib,
    image: np.ndarray,
    plate: np.ndarray,
    shadow: FloorShadow,
    params: FloorShadowParams | None = None,
) -> np.ndarray | None:
    """Pixels of one view that may be explained as the floor shadow: (H, W) bool or None.

    A pixel qualifies where its ray meets the floor in a shadow cell and its brightness
    ratio to the plate is within ``ratio_tolerance`` of that cell's. None: no shadow.
    """
    params = params or FloorShadowParams()
    seen = shadow_cells_in_view(shadow, cam)
    if seen is None:
        return None
    cells, uv, depth = seen
    h, w = cam.shape
    lightest = np.zeros((h, w), np.float32)
    darkest = np.full((h, w), 2.0, np.float32)
    col = np.clip(np.rint(uv[:, 0]).astype(np.intp), 0, w - 1)
    row = np.clip(np.rint(uv[:, 1]).astype(np.intp), 0, h - 1)
    cell_ratio = shadow.ratio[cells[:, 0], cells[:, 1]]
    np.maximum.at(lightest, (row, col), cell_ratio)
    np.minimum.at(darkest, (row, col), cell_ratio)
    # splatted cell centres leave gaps where a cell spans more than a pixel; a pixel may
    # be any shade between the lightest and the darkest cell around it (a soft edge)
    spacing = float(np.max(shadow.cell * cam.focal / depth))
    radius = int(np.ceil(spacing / 2.0))
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1,) * 2)
    lightest_near = np.asarray(cv2.dilate(lightest, kernel))
    darkest_near = np.asarray(cv2.erode(darkest, kernel))
    tol = params.ratio_tolerance
    floor = np.maximum(darkest_near - tol, shadow.darkest - tol)
    within = np.zeros((h, w), bool)
    # the blurred ratio divides the noise, but next to a dark leg it is pulled below the
    # shadow's: the floor pixel beside the leg then counted as the person (a one-pixel rim
    # along every leg standing in its shadow, 0.9 % of the default studio's person pixels),
    # so a pixel whose own (unblurred) ratio fits qualifies too
    own = None
    for sigma in (params.blur_sigma_px, 0.0):
        ratio = _ratio(blurred(image, sigma), blurred(plate, sigma))
        within |= (ratio >= floor) & (ratio <= lightest_near + tol)
        own = ratio
    assert own is not None
    # ... but the blur also lifts the edge pixel of a black garment towards the floor beside
    # it: a pixel whose own ratio is darker than any shadow there is the garment
    if params.own_ratio_slack is not None:
        within &= own >= floor - params.own_ratio_slack
    return (lightest_near > 0) & within


def body_projections(
    sdfs: Mapping[str, np.ndarray],
    cameras: Sequence[CameraCalib],
    volume: VolumeBox,
    params: FloorShadowParams | None = None,
) -> dict[str, np.ndarray]:
    """Where each view sees the body a first pass found: camera id -> (H, W) bool.

    sdfs : camera id -> (H, W) float32, signed distances of the first-pass silhouettes
    returns : the projection of a tolerant hull (``body_missed_fraction``) shrunk by
        ``body_erode_px``; empty when no such hull can be built (too few views, nobody)
    """
    params = params or FloorShadowParams()
    views = [SilhouetteView(cam, sdfs[cam.id]) for cam in cameras if cam.id in sdfs]
    hull = body_hull(views, volume, params)
    if hull is None:
        return {}
    return {view.camera.id: body_in_view(hull, view.camera, params) for view in views}


def body_hull(
    views: Sequence[SilhouetteView],
    volume: VolumeBox,
    params: FloorShadowParams,
    threads: int = 1,
) -> VoxelField | None:
    """The first pass's tolerant hull (``body_missed_fraction``), None when there is none
    (no first pass, too few views, nobody); ``threads`` as ``hull.visual_hull``'s."""
    if params.body_missed_fraction is None or not views:
        return None
    k = int(params.body_missed_fraction * len(views))
    hull_params = HullParams(
        voxel_size=params.body_voxel_size, levels=3, max_missed_views=k, min_views=k + 1
    )
    try:
        return visual_hull(views, volume, hull_params, threads)
    except ReconstructionError:
        return None


def body_in_view(
    hull: VoxelField,
    cam: CameraCalib,
    params: FloorShadowParams,
    window: tuple[slice, slice] | None = None,
) -> np.ndarray:
    """``hull``'s projection into ``cam`` shrunk by ``body_erode_px``: (H, W) bool, or
    (h, w) on ``window`` (rows, cols) of the image (the same pixels, computed around it)."""
    r = params.body_erode_px
    h, w = cam.shape
    rows, cols = window or (slice(0, h), slice(0, w))
    # the erosion looks r pixels beyond the window
    top, left = max(rows.start - r, 0), max(cols.start - r, 0)
    grown = (slice(top, min(rows.stop + r, h)), slice(left, min(cols.stop + r, w)))
    seen = hull_projection(hull, cam, grown if window is not None else None)
    if r:
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        seen = np.asarray(cv2.erode(seen.astype(np.uint8), kernel)).astype(bool)
    if window is None:
        return seen
    return seen[rows.start - top : rows.stop - top, cols.start - left : cols.stop - left]


def shadow_like(
    image: np.ndarray,
    plate: np.ndarray,
    noise: float = 1.0,
    params: FloorShadowParams | None = None,
) -> np.ndarray:
    """Pixels a shadow could explain, wherever they are: (H, W) bool.

    Darker than the plate (blurred brightness ratio in [``min_ratio``, ``max_ratio``]) with
    its chroma kept (distortion under ``chroma_threshold`` times ``noise``).
    """
    params = params or FloorShadowParams()
    ratio, chroma, _ = _colour_model(
        blurred(image, params.blur_sigma_px), blurred(plate, params.blur_sigma_px)
    )
    return (
        (ratio >= params.min_ratio)
        & (ratio <= params.max_ratio)
        & (chroma < params.chroma_threshold * noise)
    )
