"""Do the silhouettes agree? The hull against what the views see of the person.

A part of the person missing from the silhouettes of more views than the hull tolerates
(``HullParams.max_missed_views``) is carved away in 3D. When that part is the trunk, the
hull falls apart into limbs, and a later stage would reject a leg-sized mesh for reasons
that send the operator to the wrong place. So the hull is compared with a *loose* hull,
which lets every point fall outside a quarter of the silhouettes: its height and volume
are what the views together see of the person. And the trunk is found where at least a
fifth of the views see something (a *vote* hull: a trunk erased from most views is still
there), and every view whose silhouette misses most of it is counted. A hull far shorter
or smaller than the loose one, or a trunk missed by more views than ``max_trunk_missed``,
fails with ``HULL_COLLAPSED``, naming how many views miss the trunk.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from stc_service.reconstruction.errors import FailureReason, ReconstructionError
from stc_service.reconstruction.hull import SilhouetteView, VolumeBox, VoxelField, inside_grid


@dataclass(frozen=True)
class ConsistencyParams:
    """The hull-collapse check.

    loose_missed_fraction : the loose hull lets a point fall outside this fraction of views
    vote_fraction : the trunk is looked for where at least this fraction of views see it
    max_trunk_missed : fail when more than this fraction of the views miss the trunk
    voxel_size : grid of the loose hull, metres
    min_height_fraction : the hull must be at least this fraction of the loose hull's height
    min_volume_fraction : ... and of its volume
    trunk_band : (low, high) fraction of the loose hull's height where the trunk is
    trunk_radius : metres around the loose hull's vertical axis that count as trunk
    miss_fraction : a view misses the trunk when fewer of its trunk points fall inside
        its silhouette than this
    levels : the loose hulls are evaluated coarse to fine over this many resolutions
        (``hull.inside_grid``; 1 = every cell of the grid)
    """

    loose_missed_fraction: float = 0.25
    vote_fraction: float = 0.2
    max_trunk_missed: float = 0.3
    voxel_size: float = 0.04
    min_height_fraction: float = 0.6
    min_volume_fraction: float = 0.35
    trunk_band: tuple[float, float] = (0.45, 0.7)
    trunk_radius: float = 0.15
    miss_fraction: float = 0.5
    levels: int = 1


@dataclass(frozen=True)
class HullAgreement:
    """The hull against the loose hull: heights (m), volumes (m^3), views missing the trunk."""

    height: float
    loose_height: float
    volume: float
    loose_volume: float
    views_missing_trunk: tuple[str, ...]


def _inside_extent(corner: np.ndarray, size: float, inside: np.ndarray) -> tuple[float, float]:
    """Height (m) of the inside voxels and their volume (m^3)."""
    index = np.argwhere(inside)
    if len(index) == 0:
        return 0.0, 0.0
    z = corner[2] + (index[:, 2] + 0.5) * size
    return float(z.max() - z.min() + size), float(len(index) * size**3)


def hull_agreement(
    hull: VoxelField,
    views: Sequence[SilhouetteView],
    volume: VolumeBox,
    params: ConsistencyParams | None = None,
    threads: int = 1,
) -> HullAgreement:
    """Measure the hull against the loose hull of the same views (``threads``: the loose
    hulls' points evaluated on this many threads, the same hulls)."""
    params = params or ConsistencyParams()
    lo = np.asarray(volume.lo, float)
    hi = np.asarray(volume.hi, float)
    size = params.voxel_size
    shape = np.maximum(np.ceil((hi - lo) / size).astype(int), 1)
    grid = (int(shape[0]), int(shape[1]), int(shape[2]))
    k = max(1, int(params.loose_missed_fraction * len(views)))
    loose = inside_grid(views, lo, grid, size, k, k + 1, params.levels, threads=threads)
    loose_height, loose_volume = _inside_extent(lo, size, loose)
    height, hull_volume = _inside_extent(hull.corner, hull.voxel_size, hull.inside())

    missing: list[str] = []
    k_vote = max(k, int((1.0 - params.vote_fraction) * len(views)))
    voted = inside_grid(views, lo, grid, size, k_vote, k_vote + 1, params.levels, threads=threads)
    points = lo + (np.argwhere(voted) + 0.5) * size
    if len(points):
        z0, z1 = points[:, 2].min(), points[:, 2].max()
        band = (points[:, 2] >= z0 + params.trunk_band[0] * (z1 - z0)) & (
            points[:, 2] <= z0 + params.trunk_band[1] * (z1 - z0)
        )
        axis = np.median(points[band, :2], axis=0) if band.any() else np.zeros(2)
        trunk = points[band & (np.linalg.norm(points[:, :2] - axis, axis=1) <= params.trunk_radius)]
        for view in views:
            uv, _, valid = view.camera.project(trunk.astype(np.float32))
            if not valid.any():
                continue
            inside = view.sample(uv[valid]) > 0
            if inside.mean() < params.miss_fraction:
                missing.append(view.camera.id)
    return HullAgreement(height, loose_height, hull_volume, loose_volume, tuple(missing))


def check_hull(
    hull: VoxelField,
    views: Sequence[SilhouetteView],
    volume: VolumeBox,
    params: ConsistencyParams | None = None,
    threads: int = 1,
) -> HullAgreement:
    """The agreement, or ReconstructionError(HULL_COLLAPSED) when the hull fell apart."""
    params = params or ConsistencyParams()
    agreement = hull_agreement(hull, views, volume, params, threads)
    short = agreement.height < params.min_height_fraction * agreement.loose_height
    small = agreement.volume < params.min_volume_fraction * agreement.loose_volume
    no_trunk = len(agreement.views_missing_trunk) > params.max_trunk_missed * len(views)
    if short or small or no_trunk:
        n = len(agreement.views_missing_trunk)
        named = ", ".join(agreement.views_missing_trunk[:6]) + (", ..." if n > 6 else "")
        raise ReconstructionError(
            FailureReason.HULL_COLLAPSED,
            f"silhouettes disagree: the hull fell apart ({agreement.height:.2f} m tall and "
            f"{1000 * agreement.volume:.0f} L of the {agreement.loose_height:.2f} m and "
            f"{1000 * agreement.loose_volume:.0f} L the views see), {n} views miss the trunk"
            + (f" ({named})" if n else "")
            + "; the clothing may match the backdrop or the light changed since the clean "
            "plates: look at the views with `stc reconstruct --debug DIR`",
        )
    return agreement
