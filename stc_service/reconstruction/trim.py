"""Trimming a view's silhouette to what the other views confirm (the dual of ``fill.py``).

A shadow, a reflection or a faint shade on the floor that one view counts as the person is
seen there by that view alone: the rays of the other views through those floor points
find no person, so a *tolerant* hull (a point may fall outside ``missed_fraction`` of the
views) does not contain them. Projected back into the view and grown by ``dilate_px``
(the hull is sampled on voxels, the outline on pixels), that hull is everything the views
together vouch for; a silhouette pixel outside it is dropped *if it could be a shadow*
(``removable``: darker than the plate, its chroma kept). A part of the person that more
than the tolerated views miss is not in the hull either, but the views that do see it keep
it unless it looks like a shadow (a trunk erased from 35 of 50 views stays in the other 15,
so the hull check still counts the views that miss it).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from stc_service.reconstruction.calib import CameraCalib
from stc_service.reconstruction.errors import ReconstructionError
from stc_service.reconstruction.fill import hull_projection
from stc_service.reconstruction.hull import HullParams, SilhouetteView, VolumeBox, visual_hull
from stc_service.reconstruction.silhouette import signed_distance


@dataclass(frozen=True)
class TrimParams:
    """Trimming to the tolerant hull.

    missed_fraction : the tolerant hull's points may fall outside this fraction of views.
        A shadow one or a few views keep is outside any such hull; a tenth (the fill's)
        also dropped black trousers on a black floor from the views that saw them, because
        the views with the dark wall behind (more than a tenth) miss them: dark two-piece
        46 % -> 22 % wrong pixels (median view) at 0.4, the hard-light black suit 1.9 % either
        way (docs/appearance.md)
    dilate_px : the hull's projection is grown by this many pixels first
    voxel_size : finest voxel of the tolerant hull, metres (fine enough for fingers)
    levels : resolutions of the coarse-to-fine hull
    min_views : with fewer views the tolerant hull tolerates nothing: no trimming
    """

    missed_fraction: float = 0.4
    dilate_px: int = 2
    voxel_size: float = 0.01
    levels: int = 4
    min_views: int = 16


def trim_to_views(
    masks: Mapping[str, np.ndarray],
    sdfs: Mapping[str, np.ndarray],
    cameras: Sequence[CameraCalib],
    volume: VolumeBox,
    params: TrimParams | None = None,
    removable: Callable[[str], np.ndarray] | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], int]:
    """Every view's silhouette less what the tolerant hull does not vouch for.

    masks, sdfs : camera id -> (H, W) bool silhouette and its signed distance
    removable : camera id -> (H, W) bool, the pixels that may be dropped (None: any)
    returns : trimmed masks, their signed distances, pixels removed over all views (the
        inputs unchanged when there are too few views or no tolerant hull)
    """
    params = params or TrimParams()
    views = [SilhouetteView(cam, sdfs[cam.id]) for cam in cameras if cam.id in sdfs]
    if len(views) < params.min_views:
        return dict(masks), dict(sdfs), 0
    k = int(params.missed_fraction * len(views))
    tolerant = HullParams(
        voxel_size=params.voxel_size, levels=params.levels, max_missed_views=k, min_views=k + 1
    )
    try:
        hull = visual_hull(views, volume, tolerant)
    except ReconstructionError:
        return dict(masks), dict(sdfs), 0
    r = params.dilate_px
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)) if r else None
    out_masks, out_sdfs = dict(masks), dict(sdfs)
    removed = 0
    for view in views:
        cam_id = view.camera.id
        vouched = hull_projection(hull, view.camera)
        if kernel is not None:
            vouched = np.asarray(cv2.dilate(vouched.astype(np.uint8), kernel)).astype(bool)
        outside = masks[cam_id] & ~vouched
        if outside.any() and removable is not None:
            outside &= removable(cam_id)
        if outside.any():
            out_masks[cam_id] = masks[cam_id] & ~outside
            out_sdfs[cam_id] = signed_distance(out_masks[cam_id])
            removed += int(outside.sum())
    return out_masks, out_sdfs, removed
