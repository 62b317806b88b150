"""Filling a view's silhouette from the other views (cross-view-consistent hole filling).

A garment close to the background colour leaves holes and notches in a view's silhouette,
in patches that differ from view to view (they depend on what is behind the person and on
the shading). A *tolerant* hull, which lets a point fall outside ``missed_fraction`` of the
silhouettes, keeps the body where most views see it; projected back into a view, its
inside (shrunk by ``erode_px`` so that its slightly fatter outline adds nothing) is the
part of the view that the other views vouch for. The filled silhouette is the view's own
plus that part. A real gap (an arm beside the trunk) seen by more than the tolerated
views is carved from the tolerant hull and stays open; one seen by fewer may close
(the same limit as ``HullParams.max_missed_views``, with a larger tolerance).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace

import cv2
import numpy as np

from stc_service.reconstruction.calib import CameraCalib
from stc_service.reconstruction.errors import ReconstructionError
from stc_service.reconstruction.hull import (
    HullParams,
    SilhouetteView,
    VolumeBox,
    VoxelField,
    visual_hull,
)
from stc_service.reconstruction.silhouette import signed_distance


@dataclass(frozen=True)
class FillParams:
    """Cross-view filling.

    missed_fraction : the tolerant hull's points may fall outside this fraction of views
    erode_px : the tolerant hull's projection is shrunk by this many pixels first
    min_evidence : a filled pixel must differ from the plate by at least this (blurred
        score, grey levels at the reference noise); 0 = off. Measured on the sweep at 3:
        no fewer wrong pixels in the default studio (1.54 % median view either way), more
        missing on the mottled suit (4.5 % against 3.2 %), so off by default
    """

    missed_fraction: float = 0.1
    erode_px: int = 2
    min_evidence: float = 0.0
    min_views: int = 16
    """With fewer views the tolerant hull is no tighter than the hull: nothing to gain."""
    min_median_gap: float = 0.0
    """Fill only when the views disagree (0 = always): when the median view misses less
    than this fraction of its own pixels from the tolerant hull's projection, the
    silhouettes are taken as whole and what the hull vouches for as its own slack
    (concavities at the neck, armpits and crotch that few views see open: 0.5 % of the
    person's pixels, all wrong, in the default studio; the mottled suit's views miss a
    median 2 %). Measured at 0.01 (bench_appearance, 0.25 scale): default studio 0.74 % ->
    0.24 % median view, mesh 0.32 -> 0.30 cm, mottled unchanged, but hard-light / dark
    mesh 0.78 -> 1.64 cm (its fill is needed though its median gap is small), so off."""
    min_view_gap: float = 0.05
    """... but a view missing at least this fraction is filled all the same (one view that
    lost a limb while the others are whole)."""
    collapse_fractions: tuple[float, ...] = (0.1, 0.33, 0.5)
    """With ``ReconstructionParams.fill_only_on_collapse``: the tolerances
    (``missed_fraction``) tried in turn, each a reconstruction of its own, until the hull
    no longer collapses. Clothing of the backdrop's hue or black on a black floor vanishes
    in every view with that backdrop behind it (a third of the rig and more), which a
    tenth cannot fill; a larger tolerance closes concavities more views see open, so it is
    tried only when the smaller one left the hull collapsed (docs/appearance.md)."""

    def __post_init__(self) -> None:
        fractions = (self.missed_fraction, *self.collapse_fractions)
        if not all(0 <= f < 1 for f in fractions):
            raise ValueError("FillParams: missed_fraction and collapse_fractions in [0, 1)")


def hull_projection(
    hull: VoxelField, cam: CameraCalib, window: tuple[slice, slice] | None = None
) -> np.ndarray:
    """Pixels the hull's inside voxels project to: (H, W) bool (splatted, then closed).

    window : (rows, cols) slices of the image: only that part, (h, w) bool, the same pixels
        as the whole image's (computed on the window grown by the closing's reach)
    """
    index = np.argwhere(hull.inside())
    h, w = cam.shape
    rows, cols = window or (slice(0, h), slice(0, w))
    shape = (rows.stop - rows.start, cols.stop - cols.start)
    if len(index) == 0:
        return np.zeros(shape, bool)
    points = hull.centres(index).astype(np.float32)
    uv, depth, valid = cam.project(points)
    if not valid.any():
        return np.zeros(shape, bool)
    col = np.clip(np.rint(uv[valid, 0]).astype(np.intp), 0, w - 1)
    row = np.clip(np.rint(uv[valid, 1]).astype(np.intp), 0, h - 1)
    # a voxel spans about this many pixels: close the gaps between splatted centres
    radius = int(np.ceil(hull.voxel_size * cam.focal / float(np.min(depth[valid])) / 2.0))
    top, left, bottom, right = 0, 0, h, w
    if window is not None:  # a closed pixel depends on the splats within 2 radii of it
        pad = 2 * radius + 1
        top, left = max(rows.start - pad, 0), max(cols.start - pad, 0)
        bottom, right = min(rows.stop + pad, h), min(cols.stop + pad, w)
        near = (row >= top) & (row < bottom) & (col >= left) & (col < right)
        row, col = row[near] - top, col[near] - left
    out = np.zeros((bottom - top, right - left), np.uint8)
    out[row, col] = 1
    if radius > 0:
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1,) * 2)
        out = np.asarray(cv2.morphologyEx(out, cv2.MORPH_CLOSE, kernel))
    inner = (slice(rows.start - top, rows.stop - top), slice(cols.start - left, cols.stop - left))
    return out[inner].astype(bool)


def fill_from_views(
    masks: Mapping[str, np.ndarray],
    sdfs: Mapping[str, np.ndarray],
    cameras: Sequence[CameraCalib],
    volume: VolumeBox,
    hull_params: HullParams,
    params: FillParams | None = None,
    evidence: Callable[[str], np.ndarray] | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], int]:
    """Every view's silhouette plus what the other views vouch for.

    masks, sdfs : camera id -> (H, W) bool silhouette and its signed distance
    cameras : the cameras of ``masks``
    evidence : camera id -> (H, W) float32, how unlike the plate each pixel is, in units
        of ``min_evidence`` (None: every vouched pixel is added)
    returns : filled masks, their signed distances, pixels added over all views (the
        inputs unchanged when the tolerant hull cannot be built)
    """
    params = params or FillParams()
    views = [SilhouetteView(cam, sdfs[cam.id]) for cam in cameras if cam.id in sdfs]
    k = max(hull_params.max_missed_views, int(params.missed_fraction * len(views)))
    tolerant = replace(hull_params, max_missed_views=k, min_views=max(hull_params.min_views, k + 1))
    try:
        hull = visual_hull(views, volume, tolerant)
    except ReconstructionError:
        return dict(masks), dict(sdfs), 0
    kernel = None
    if params.erode_px > 0:
        r = params.erode_px
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    extras: dict[str, np.ndarray] = {}
    for view in views:
        vouched = hull_projection(hull, view.camera)
        if kernel is not None:
            vouched = np.asarray(cv2.erode(vouched.astype(np.uint8), kernel)).astype(bool)
        extras[view.camera.id] = vouched & ~masks[view.camera.id]
    gaps = {c: float(extras[c].sum()) / max(int(masks[c].sum()), 1) for c in extras}
    if not gaps:
        return dict(masks), dict(sdfs), 0
    whole = float(np.median(list(gaps.values()))) < params.min_median_gap
    out_masks: dict[str, np.ndarray] = {}
    out_sdfs: dict[str, np.ndarray] = {}
    added = 0
    for view in views:
        cam_id = view.camera.id
        extra = extras[cam_id]
        if whole and gaps[cam_id] < params.min_view_gap:
            extra = np.zeros_like(extra)
        if extra.any() and evidence is not None and params.min_evidence > 0:
            extra &= evidence(cam_id) >= params.min_evidence
        if extra.any():
            out_masks[cam_id] = masks[cam_id] | extra
            out_sdfs[cam_id] = signed_distance(out_masks[cam_id])
            added += int(extra.sum())
        else:
            out_masks[cam_id], out_sdfs[cam_id] = masks[cam_id], sdfs[cam_id]
    return out_masks, out_sdfs, added
