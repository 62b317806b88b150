"""The silhouette pixels the other views vouch for: a tolerant hull's projection.

A pixel of one view's silhouette that no tolerant hull of all the views projects to is
held by that view alone (a floor shadow a view kept, a patch of a textured wall the
colour-informed step let in). Steps that grow a silhouette from its own pixels
(``outline.py``) start only from the vouched ones, so that a wrong patch does not grow
into more of the backdrop beside it. The hull lets a point fall outside ``missed_fraction``
of the views (the trim's 0.4, ``trim.py``): a part that many views miss is still vouched
for by the views that see it.

Pure functions on arrays, no I/O.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Annotated

import numpy as np
import pydantic.dataclasses
from pydantic import Field, PositiveFloat, PositiveInt

from stc_service.reconstruction.calib import CameraCalib
from stc_service.reconstruction.errors import ReconstructionError
from stc_service.reconstruction.fill import hull_projection
from stc_service.reconstruction.hull import HullParams, SilhouetteView, VolumeBox, visual_hull
from stc_service.reconstruction.silhouette import signed_distance


@pydantic.dataclasses.dataclass(frozen=True)
class VouchedParams:
    """The tolerant hull whose projection is what the views vouch for.

    missed_fraction : a point of the hull may fall outside this fraction of the views.
        0.4 (the trim's) was chosen on textured/mottled-coarse and textured/backdrop/
        tall-male against 0.1 (which also drops outline pixels that are the person:
        grey/mottled-fine 145 -> 121 right ones, 1/1 216 -> 127) and 1 view
        (docs/appearance.md, eighth round)
    voxel_size : finest voxel, metres: 2 cm gives the same outline pixels within 3 % as 1 cm
        (cases 3, 4, 5, 8, 11, 12) at a fifth of the cost (0.33 against 1.4-1.6 s CPU a
        frame at 1/8)
    levels : resolutions of the coarse-to-fine hull
    min_views : with fewer views the hull tolerates nothing: no anchor
    """

    missed_fraction: Annotated[float, Field(ge=0, lt=1)] = 0.4
    voxel_size: PositiveFloat = 0.02
    levels: PositiveInt = 3
    min_views: PositiveInt = 16


def vouched_pixels(
    masks: Mapping[str, np.ndarray],
    cameras: Sequence[CameraCalib],
    volume: VolumeBox,
    params: VouchedParams,
) -> dict[str, np.ndarray]:
    """Each view's silhouette pixels that the tolerant hull of all views projects to.

    masks : camera id -> (H, W) bool silhouette
    cameras : the cameras of ``masks``
    returns : camera id -> (H, W) bool, inside the view's silhouette; empty (nothing
        vouched for: the caller keeps every pixel) with too few views or no hull
    """
    views = [
        SilhouetteView(cam, signed_distance(masks[cam.id])) for cam in cameras if cam.id in masks
    ]
    if len(views) < params.min_views:
        return {}
    k = int(params.missed_fraction * len(views))
    tolerant = HullParams(
        voxel_size=params.voxel_size,
        levels=params.levels,
        max_missed_views=k,
        min_views=max(k + 1, HullParams().min_views),
    )
    try:
        hull = visual_hull(views, volume, tolerant)
    except ReconstructionError:
        return {}
    return {v.camera.id: hull_projection(hull, v.camera) & masks[v.camera.id] for v in views}
