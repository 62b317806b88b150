"""Coarse-to-fine visual hull as a signed-distance-like field on a voxel grid.

Every camera contributes the signed distance of a point's projection to its silhouette
outline (pixels, > 0 inside, see ``silhouette.signed_distance``), scaled to metres at the
point's depth (``d_px * depth / focal``). The hull value of a point is the (k+1)-th smallest
of those distances over the cameras that see it (``k = max_missed_views``): a point lies
inside when it is outside at most k silhouettes, so k missing or bad views cannot cut a
limb away. The value is close to a true distance (about 1-Lipschitz), which makes the
coarse-to-fine descent safe: a cell whose value exceeds ``margin`` times its half-diagonal
is entirely inside or outside and is not subdivided. Only cells near the surface are
evaluated at the finest level, and the zero crossing of the field gives the surface to a
fraction of a voxel.

The full camera model is used, distortion included (``CameraCalib.project``). A point
seen by fewer than ``min_views`` cameras (outside their fields of view) counts as outside.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Annotated, Literal

import numpy as np
import pydantic.dataclasses
from pydantic import Field, NonNegativeInt, PositiveFloat, PositiveInt
from scipy import ndimage

from stc_service.reconstruction.calib import CameraCalib
from stc_service.reconstruction.errors import FailureReason, ReconstructionError
from stc_service.reconstruction.lattice import Lattice, ProjectedLattice, projected
from stc_service.reconstruction.parallel import chunk_bounds, map_ordered
from stc_service.reconstruction.sampling import bilinear_columns

_OUTSIDE = np.float32(-1e3)
_CHUNK = 65536


@dataclass(frozen=True)
class VolumeBox:
    """Axis-aligned capture volume, world metres; lo, hi : (3,) float."""

    lo: tuple[float, float, float] = (-1.0, -1.0, 0.0)
    hi: tuple[float, float, float] = (1.0, 1.0, 2.3)

    def __post_init__(self) -> None:
        if any(a >= b for a, b in zip(self.lo, self.hi, strict=True)):
            raise ValueError("VolumeBox: lo must be below hi on every axis")


def check_view_counts(owner: str, max_missed_views: int, min_views: int) -> None:
    """Raise ValueError unless ``min_views`` exceeds ``max_missed_views``.

    A point seen by ``min_views`` cameras may miss ``max_missed_views`` silhouettes: with
    as many misses allowed as views required, a point no silhouette holds would count.
    """
    if min_views <= max_missed_views:
        raise ValueError(
            f"{owner}: min_views must exceed max_missed_views, got {min_views} <= "
            f"{max_missed_views}"
        )


@pydantic.dataclasses.dataclass(frozen=True)
class HullParams:
    """Visual hull settings.

    voxel_size : finest voxel edge, metres, > 0
    levels : number of resolutions; the coarsest voxel is voxel_size * 2**(levels - 1)
    max_missed_views : k, silhouettes a point may fall outside of and still be inside
    min_views : cameras that must see a point for it to count (fields of view), > k
    margin : safety factor on the half-diagonal when deciding a cell is all in or out
    beyond_volume : what a hull reaching the volume's sides or top does: ``"raise"``
        (OUTSIDE_VOLUME: the person's hull), or ``"cut"``: its voxels there are made
        outside, for a hull that only vouches for pixels inside the volume (the
        colour-informed step's: a sliver of slack to the volume's side, 45 of 58 666
        voxels in dark/two-piece at 1/4, made it add nothing; docs/appearance-cases.md)
    """

    voxel_size: PositiveFloat = 0.008
    levels: PositiveInt = 4
    max_missed_views: NonNegativeInt = 1
    min_views: int = 6
    margin: Annotated[float, Field(ge=1)] = 1.6
    beyond_volume: Literal["raise", "cut"] = "raise"

    def __post_init__(self) -> None:
        check_view_counts("HullParams", self.max_missed_views, self.min_views)


@dataclass(frozen=True)
class SilhouetteView:
    """One camera and its silhouette's signed distance image.

    camera : the calibration
    signed_distance : (H, W) float32, pixels, > 0 inside the silhouette; or (h, w), a
        window of the image whose top-left pixel is ``offset`` (the window holds the whole
        silhouette: farther out the distance is the distance to the window, never more
        than the true one)
    offset : (column, row) of the window's first pixel in the image
    """

    camera: CameraCalib
    signed_distance: np.ndarray
    offset: tuple[int, int] = (0, 0)

    def sample(self, uv: np.ndarray) -> np.ndarray:
        """Signed distance (pixels) at image positions uv (N, 2) -> (N,) float32."""
        return self.sample_columns(uv[:, 0], uv[:, 1])

    def sample_columns(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """:meth:`sample` at columns u (N,) and rows v (N,) given apart."""
        if self.offset == (0, 0) and self.signed_distance.shape == self.camera.shape:
            return bilinear_columns(self.signed_distance, u, v)
        h, w = self.signed_distance.shape
        u = u - u.dtype.type(self.offset[0])
        v = v - v.dtype.type(self.offset[1])
        # bilinear clamps to the window; the points outside it are overwritten below
        values = bilinear_columns(self.signed_distance, u, v)
        out = np.flatnonzero((u < 0) | (u > w - 1) | (v < 0) | (v > h - 1))
        uo, vo = u[out], v[out]
        gap_u = np.maximum(np.maximum(-uo, uo - (w - 1)), 0.0)
        gap_v = np.maximum(np.maximum(-vo, vo - (h - 1)), 0.0)
        values[out] = -0.5 - np.sqrt(gap_u * gap_u + gap_v * gap_v)
        return values


@dataclass
class VoxelField:
    """A scalar field on a regular grid of voxel centres.

    corner : (3,) float, world position of the grid's lower corner (not a voxel centre)
    voxel_size : float, metres
    values : (nx, ny, nz) float32, metres, > 0 inside the surface
    exact : (nx, ny, nz) bool, where ``values`` was evaluated at this resolution
        (elsewhere it is inherited from a coarser cell: the sign is right, the size a bound)
    """

    corner: np.ndarray
    voxel_size: float
    values: np.ndarray
    exact: np.ndarray
    stats: dict[str, float] = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int, int]:
        nx, ny, nz = self.values.shape
        return (nx, ny, nz)

    def centres(self, index: np.ndarray) -> np.ndarray:
        """Integer voxel indices (N, 3) -> world centres (N, 3) float64."""
        return self.corner + (np.asarray(index, dtype=np.float64) + 0.5) * self.voxel_size

    def inside(self) -> np.ndarray:
        """(nx, ny, nz) bool, voxel centres inside the surface."""
        return self.values > 0


def hull_values(
    points: np.ndarray,
    views: Sequence[SilhouetteView],
    max_missed: int,
    min_views: int,
    threads: int = 1,
) -> np.ndarray:
    """The hull field at world points.

    points : (N, 3) float, world metres
    threads : chunks of the points evaluated side by side (``parallel.py``; the same values)
    returns : (N,) float32, metres (> 0 inside); ``-1000`` where too few cameras see the point
    """
    out = np.empty(len(points), dtype=np.float32)

    def evaluate(bounds: tuple[int, int]) -> None:
        start, stop = bounds
        chunk = np.asarray(points[start:stop], dtype=np.float32)
        out[start:stop] = _field(
            lambda row: views[row].camera.project_columns(chunk),
            len(chunk),
            views,
            max_missed,
            min_views,
        )

    map_ordered(evaluate, chunk_bounds(len(points), _CHUNK, threads), threads)
    return out


def lattice_values(
    lattice: Lattice,
    flat: np.ndarray | None,
    views: Sequence[SilhouetteView],
    max_missed: int,
    min_views: int,
    threads: int = 1,
) -> np.ndarray:
    """:func:`hull_values` at centres of a fixed grid, from projections kept across frames
    (``lattice.py``): the same values.

    flat : (N,) int64 C-order cells of ``lattice`` (``Lattice.flat``); None = every cell
    returns : (N,) float32, metres (> 0 inside); ``-1000`` where too few cameras see the point
    """
    tables = [projected(view.camera, lattice) for view in views]
    count = lattice.count if flat is None else len(flat)
    out = np.empty(count, dtype=np.float32)

    def evaluate(bounds: tuple[int, int]) -> None:
        start, stop = bounds
        at = slice(start, stop) if flat is None else flat[start:stop]
        out[start:stop] = _field(
            lambda row: _kept_columns(tables[row], at), stop - start, views, max_missed, min_views
        )

    map_ordered(evaluate, chunk_bounds(count, _CHUNK, threads), threads)
    return out


def lattice_inside(
    lattice: Lattice,
    flat: np.ndarray | None,
    views: Sequence[SilhouetteView],
    max_missed: int,
    min_views: int,
    threads: int = 1,
) -> np.ndarray:
    """``lattice_values(...) > 0`` from the silhouettes' sides alone: (N,) bool.

    The k-th smallest distance (k = ``max_missed``, the views that do not see a point
    counting as +inf) is > 0 exactly when at most k of the views that see the point have
    it on or outside their outline; a view's side is the sign of its pixel distance (the
    depth scale is positive). So no distances in metres, no (views, points) table, no
    partition.
    """
    tables = [projected(view.camera, lattice, need_depth=False) for view in views]
    count = lattice.count if flat is None else len(flat)
    out = np.empty(count, dtype=bool)
    k = min(max_missed, len(views) - 1)

    def evaluate(bounds: tuple[int, int]) -> None:
        start, stop = bounds
        at = slice(start, stop) if flat is None else flat[start:stop]
        n = stop - start
        outside = np.zeros(n, dtype=np.int32)
        seen = np.zeros(n, dtype=np.int32)
        for view, table in zip(views, tables, strict=True):
            u, v, valid = table.u[at], table.v[at], table.valid[at]
            if n and valid.all():
                outside += view.sample_columns(u, v) <= 0
                seen += 1
                continue
            index = np.flatnonzero(valid)
            if len(index):
                outside[index] += view.sample_columns(u[index], v[index]) <= 0
                seen[index] += 1
        out[start:stop] = (seen >= min_views) & (outside <= k)

    map_ordered(evaluate, chunk_bounds(count, _CHUNK, threads), threads)
    return out


Columns = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
"""u (N,), v (N,), depth (N,), valid (N,) of points in one camera."""


def _kept_columns(table: ProjectedLattice, at: slice | np.ndarray) -> Columns:
    assert table.depth is not None
    return table.u[at], table.v[at], table.depth[at], table.valid[at]


def _field(
    project: Callable[[int], Columns],
    n: int,
    views: Sequence[SilhouetteView],
    max_missed: int,
    min_views: int,
) -> np.ndarray:
    """The hull field of ``n`` points whose projection into ``views[row]`` is
    ``project(row)``: (n,) float32."""
    k = min(max_missed, len(views) - 1)
    if k <= 1:  # the hull's own tolerance: running minima, no (views, points) table
        value, seen = _running_minimum(project, n, views, second=k == 1)
    else:
        value, seen = _kth_smallest(project, n, views, k)
    return np.where(seen >= min_views, value, _OUTSIDE)


def _metric_distances(
    columns: Columns, view: SilhouetteView
) -> tuple[np.ndarray | slice, np.ndarray] | None:
    """(the points ``view`` sees: indices, or ``slice(None)`` when it sees them all; their
    signed distances in metres) or None when it sees none."""
    cam = view.camera
    u, v, depth, valid = columns
    if len(u) and valid.all():  # the usual case in a studio: no gathers, no scatters
        return slice(None), view.sample_columns(u, v) * depth * np.float32(1.0 / cam.focal)
    index = np.flatnonzero(valid)
    if len(index) == 0:
        return None
    d_px = view.sample_columns(u[index], v[index])
    return index, d_px * depth[index] * np.float32(1.0 / cam.focal)


def _running_minimum(
    project: Callable[[int], Columns], n: int, views: Sequence[SilhouetteView], second: bool
) -> tuple[np.ndarray, np.ndarray]:
    """The smallest distance over the views that see each point (``second``: the second
    smallest, k = 1, the same value ``np.partition`` picks), kept as the views go by; and
    how many views see each point."""
    low = np.full(n, np.inf, dtype=np.float32)
    next_low = np.full(n, np.inf, dtype=np.float32) if second else None
    seen = np.zeros(n, dtype=np.int32)
    for row, view in enumerate(views):
        got = _metric_distances(project(row), view)
        if got is None:
            continue
        index, d = got
        old_low = low[index]
        if next_low is not None:
            next_low[index] = np.minimum(next_low[index], np.maximum(old_low, d))
        low[index] = np.minimum(old_low, d)
        seen[index] += 1
    return (next_low if next_low is not None else low), seen


def _kth_smallest(
    project: Callable[[int], Columns], n: int, views: Sequence[SilhouetteView], k: int
) -> tuple[np.ndarray, np.ndarray]:
    """The k-th smallest distance (0-based) through a (views, points) table, and how many
    views see each point."""
    per_view = np.full((len(views), n), np.inf, dtype=np.float32)
    for row, view in enumerate(views):
        got = _metric_distances(project(row), view)
        if got is not None:
            index, d = got
            per_view[row, index] = d
    seen = np.isfinite(per_view).sum(axis=0)
    # along contiguous rows: the transposed copy and the partition cost half the partition
    # down the columns
    per_point = np.ascontiguousarray(per_view.T)
    return np.partition(per_point, k, axis=1)[:, k], seen


def inside_grid(
    views: Sequence[SilhouetteView],
    lo: np.ndarray,
    shape: tuple[int, int, int],
    size: float,
    max_missed: int,
    min_views: int,
    levels: int = 1,
    margin: float = 1.6,
    threads: int = 1,
) -> np.ndarray:
    """Which centres ``lo + (index + 0.5) * size`` of a grid are inside the hull of
    tolerance ``max_missed``: (nx, ny, nz) bool.

    ``levels`` > 1 evaluates coarse to fine, as :func:`visual_hull` does: a cell of a
    coarser grid whose value exceeds ``margin`` times its half-diagonal is all inside or
    all outside and is not evaluated further (the same answer wherever the field is
    1-Lipschitz), so only the cells near the surface reach the given grid. The grids are
    fixed by ``lo``, so their projections are kept across frames (``lattice.py``), and
    the given grid's cells are decided by their sides alone (:func:`lattice_inside`).
    """
    shape = (int(shape[0]), int(shape[1]), int(shape[2]))
    steps = max(levels - 1, 0)
    factor = 2**steps
    cell = size * factor
    level_shape = tuple(-(-n // factor) for n in shape)
    lattice = Lattice.of(lo, cell, level_shape)
    if steps == 0:
        inside = lattice_inside(lattice, None, views, max_missed, min_views, threads)
        return inside.reshape(level_shape)[: shape[0], : shape[1], : shape[2]]
    values = lattice_values(lattice, None, views, max_missed, min_views, threads)
    values = values.reshape(level_shape)
    for step in range(steps):
        boundary = np.abs(values) <= margin * cell * np.sqrt(3.0) / 2.0
        cell /= 2.0
        level_shape = tuple(2 * n for n in level_shape)
        lattice = Lattice.of(lo, cell, level_shape)
        refine = lattice.flat(np.argwhere(_upsample(boundary)))
        if step == steps - 1:
            break
        values = _upsample(values)
        values.reshape(-1)[refine] = lattice_values(
            lattice, refine, views, max_missed, min_views, threads
        )
    # the given grid: only the sign is asked
    inside = _upsample(values) > 0
    inside.reshape(-1)[refine] = lattice_inside(
        lattice, refine, views, max_missed, min_views, threads
    )
    return inside[: shape[0], : shape[1], : shape[2]]


def _grid_centres(corner: np.ndarray, size: float, index: np.ndarray) -> np.ndarray:
    return corner + (index.astype(np.float64) + 0.5) * size


def _upsample(array: np.ndarray) -> np.ndarray:
    return array.repeat(2, axis=0).repeat(2, axis=1).repeat(2, axis=2)


def _crop_to(keep: np.ndarray, pad: int) -> tuple[slice, slice, slice] | None:
    """The bounding box of ``keep`` grown by ``pad`` cells, clipped to the grid."""
    nz = np.nonzero(keep)
    if len(nz[0]) == 0:
        return None
    sl = []
    for axis, idx in enumerate(nz):
        lo = max(int(idx.min()) - pad, 0)
        hi = min(int(idx.max()) + pad + 1, keep.shape[axis])
        sl.append(slice(lo, hi))
    return (sl[0], sl[1], sl[2])


def visual_hull(
    views: Sequence[SilhouetteView],
    volume: VolumeBox,
    params: HullParams | None = None,
    threads: int = 1,
) -> VoxelField:
    """Carve the hull from coarse to fine inside ``volume``.

    views : the usable cameras with their silhouettes
    threads : the field's points evaluated on this many threads (the same hull)
    returns : the field at ``params.voxel_size`` on the bounding box of the hull (a few
        voxels of margin), evaluated exactly in a band around the surface
    raises : ReconstructionError (TOO_FEW_VIEWS, NO_PERSON, OUTSIDE_VOLUME)
    """
    params = params or HullParams()
    if len(views) < params.min_views:
        raise ReconstructionError(
            FailureReason.TOO_FEW_VIEWS,
            f"{len(views)} usable views, the hull needs at least {params.min_views} "
            "(HullParams.min_views)",
        )
    lo = np.asarray(volume.lo, dtype=np.float64)
    hi = np.asarray(volume.hi, dtype=np.float64)
    size = params.voxel_size * 2 ** (params.levels - 1)
    shape = np.maximum(np.ceil((hi - lo) / size).astype(int), 1)
    corner = lo.copy()
    # the coarsest grid hangs from the volume's corner: its projections are kept
    values = lattice_values(
        Lattice.of(corner, size, tuple(shape)),
        None,
        views,
        params.max_missed_views,
        params.min_views,
        threads,
    ).reshape(tuple(shape))
    exact = np.ones(values.shape, dtype=bool)
    evaluated = values.size
    if not (values > 0).any():
        raise ReconstructionError(
            FailureReason.NO_PERSON,
            "no point of the capture volume lies inside the silhouettes: nobody in the "
            "volume, or the clean plates do not match the frames",
        )

    for _ in range(params.levels - 1):
        boundary = np.abs(values) <= params.margin * size * np.sqrt(3.0) / 2.0
        crop = _crop_to(values > -params.margin * size * np.sqrt(3.0) / 2.0, pad=1)
        if crop is None:
            break
        corner = corner + np.array([s.start for s in crop]) * size
        values, boundary = values[crop], boundary[crop]
        size /= 2.0
        values = _upsample(values)
        exact = _upsample(boundary)
        index = np.argwhere(exact)
        values[exact] = hull_values(
            _grid_centres(corner, size, index),
            views,
            params.max_missed_views,
            params.min_views,
            threads,
        )
        evaluated += len(index)

    inside = values > 0
    if not inside.any():
        raise ReconstructionError(
            FailureReason.NO_PERSON,
            "the visual hull is empty: no point lies inside enough silhouettes; check the "
            "clean plates and the calibration, or raise HullParams.max_missed_views",
        )
    if params.beyond_volume == "cut":
        inside = _cut_to_volume(corner, size, values, lo, hi)
    _check_volume(corner, size, np.argwhere(inside), lo, hi)
    crop = _crop_to(inside, pad=3)
    assert crop is not None
    corner = corner + np.array([s.start for s in crop]) * size
    values, exact = values[crop], exact[crop]
    cavities = fill_cavities(values)
    inside = values > 0
    field_ = VoxelField(corner=corner, voxel_size=size, values=values, exact=exact)
    field_.stats = {
        "hull_voxels_evaluated": float(evaluated),
        "hull_inside_voxels": float(inside.sum()),
        "hull_volume_m3": float(inside.sum() * size**3),
        "hull_cavity_voxels_filled": float(cavities),
    }
    return field_


def fill_cavities(values: np.ndarray) -> int:
    """Make enclosed pockets of outside inside, in place; returns how many voxels.

    Where the silhouettes of two or more views have a hole (a pixel of the person too close
    to the background colour), their cones cross inside the body and leave small bubbles;
    a person has no inner cavities. Outside space reached from the grid's sides or top is
    kept (the floor face is the feet's side and does not count).
    """
    outside = values <= 0
    labels, count = ndimage.label(outside)
    if count <= 1:
        return 0
    border = np.concatenate(
        [
            labels[0].ravel(),
            labels[-1].ravel(),
            labels[:, 0].ravel(),
            labels[:, -1].ravel(),
            labels[:, :, -1].ravel(),
        ]
    )
    exterior = np.zeros(count + 1, dtype=bool)
    exterior[np.unique(border)] = True
    exterior[0] = True  # label 0 is the inside
    pockets = ~exterior[labels]
    values[pockets] = np.abs(values[pockets]) + np.float32(1e-4)
    return int(pockets.sum())


def _cut_to_volume(
    corner: np.ndarray, size: float, values: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> np.ndarray:
    """Make outside, in place, the inside voxels :func:`_check_volume` would refuse (on the
    volume's sides or top); returns the inside voxels left, (nx, ny, nz) bool.

    raises : ReconstructionError (NO_PERSON) when nothing is left
    """
    axes = [corner[a] + (np.arange(values.shape[a]) + 0.5) * size for a in range(3)]
    x, y, z = (axes[0][:, None, None], axes[1][None, :, None], axes[2][None, None, :])
    beyond = (x < lo[0] + size) | (x > hi[0] - size) | (y < lo[1] + size) | (y > hi[1] - size)
    beyond = beyond | (z > hi[2] - size)
    cut = (values > 0) & beyond
    values[cut] = -np.abs(values[cut]) - np.float32(1e-4)
    inside = values > 0
    if not inside.any():
        raise ReconstructionError(
            FailureReason.NO_PERSON, "the visual hull lies only on the capture volume's sides"
        )
    return inside


def _check_volume(
    corner: np.ndarray, size: float, inside_index: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> None:
    """A person must not reach the sides or the top of the volume (voxels on its faces).

    The floor is the volume's bottom face, where the feet stand, so it is not checked.
    """
    centres = _grid_centres(corner, size, inside_index)
    first, last = centres.min(axis=0), centres.max(axis=0)
    touching = [f"-{a}" for a, v, b in zip("xy", first[:2], lo[:2], strict=True) if v < b + size]
    touching += [f"+{a}" for a, v, b in zip("xy", last[:2], hi[:2], strict=True) if v > b - size]
    if last[2] > hi[2] - size:
        touching.append("top")
    if touching:
        raise ReconstructionError(
            FailureReason.OUTSIDE_VOLUME,
            f"the person reaches past the capture volume ({', '.join(touching)} side); "
            "move into the volume or enlarge the rig's volume box",
        )
