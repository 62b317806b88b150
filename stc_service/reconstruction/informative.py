"""Carving only where a view could have told the person from its backdrop.

A silhouette pixel that matches the clean plate is evidence that nothing stands there only
if the person, had they been there, would have looked different from the plate. Clothing
of the backdrop's colour in front of the wall matches the plate within the noise (15-19 %
of such a suit's pixels under 5 grey levels), so a view with the wall behind the suit says
nothing about it; a steeper view with the floor behind it does.

The rule here is per point and per view, from the views themselves: a point of the volume
that several views see as the person (inside their silhouettes, away from the outline)
has the colours those views record there (each camera's colours brought to one scale by
its gains, compared on the floor every camera sees, ``camera_gains``). A view that sees the
point *outside* its silhouette vetoes it only when the colour it records there differs from
every one of those colours by more than the noise; a view whose pixel there looks like the
person is *uninformative* and neither carves nor supports. A point survives when few views
veto it (``missed_fraction``) and enough see it as the person (``min_support_fraction``).
Each view's silhouette is then its own plus the survivors' projection over the pixels it
did not veto: the part a garment of the backdrop's colour lost in front of the wall comes
back from the views that saw it against the floor. A survivor adds a view's pixel only
where the view's colour matches the colours of the supporting views that see the survivor
*first* along their rays (``visible_match_fraction``): those look at that very surface
point, while a slack point's supporters look past it at different parts of the body.

Pure functions on arrays, no I/O.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Annotated

import cv2
import numpy as np
import pydantic.dataclasses
from pydantic import Field, PositiveFloat, PositiveInt

from stc_service.reconstruction.calib import CameraCalib
from stc_service.reconstruction.errors import ReconstructionError
from stc_service.reconstruction.fill import hull_projection
from stc_service.reconstruction.hull import HullParams, SilhouetteView, VolumeBox, visual_hull
from stc_service.reconstruction.silhouette import as_rgb_float, channel_dot, signed_distance

_CHUNK = 8192


@pydantic.dataclasses.dataclass(frozen=True)
class InformativeParams:
    """Colour-informed carving.

    voxel_size : edge of the finest voxels the rule is evaluated on, metres (with
        ``voxel_px``: the largest, at the coarsest images)
    voxel_px : the finest voxel follows the images' resolution: ``voxel_size`` halved
        while it is wider than about this many pixels at the cameras' median distance to
        the volume's centre (:func:`at_resolution`), down to ``min_voxel_size``, with one
        level more per halving (the coarsest voxel stays the same); None = ``voxel_size``
        at every resolution (the seventh round). A 2 cm voxel is 0.8 px on the sim rig at
        1/8 scale but 1.6 px at 1/4: its survivors then miss the pixels between them and
        the rule's hull carves the part they were to bring back (grey/backdrop at 1/4:
        4.75 % missing, 6.73 cm; docs/appearance.md, eighth round). 1 keeps 2 cm at 1/8
        (0.8 px: the rounds before were tuned there), 1 cm at 1/4, 5 mm at 1/2
    min_voxel_size : the finest voxel ``voxel_px`` may ask for, metres (the voxel work
        grows with the surface in voxels)
    colour_tolerance : colour distance (grey levels, at the reference noise; scaled like
        the silhouette thresholds) under which a view's colour matches the person's there
    missed_fraction : a point survives at most this fraction of the views vetoing it
        (0.1 let more slack through: grey/backdrop 14.2 % wrong against 10.0 %)
    min_support_fraction : ... and needs at least this fraction of the views seeing it
        inside their silhouettes (eroded by ``support_erode_px``, away from mixed pixels)
    support_erode_px : erosion of the silhouettes whose colours describe the person
    blur_sigma_px : blur of the images before their colours are compared (noise)
    min_views : with fewer views there are too few to vouch for a part: off
    floor_step : spacing of the floor points the cameras' gains are compared on, metres
    levels : resolutions, coarse to fine; the coarsest voxel is voxel_size * 2**(levels-1)
    hull_erode_px : the hull's projection is shrunk by this many pixels before the
        uninformative pixels in it are added; 1 trades the rim of slack for missing pixels
        (grey/mottled 4.6 % wrong, 1.7 % missing against 6.5 / 0.5 %, median view), not run
        on the meshes, so 0
    min_median_added : the silhouettes change only when the median view would gain at
        least this fraction of its own pixels: where the views already agree (the default
        studio: 0.3 %), what is left to add is the slack of parts no view can tell from a
        backdrop of their colour (blue jeans against the grey-blue wall), not a lost part
        (the issue's mottled suit: 10 %); read off those two cases (docs/appearance.md)
    band_m : width of the band outside each silhouette that :func:`median_band_gain`
        looks at before any voxel work, metres at the volume's nearest depth (3-4 px at
        1/8 scale on the sim rig)
    matching_fraction : a view that sees the point outside its silhouette in a colour
        that matches fewer than this fraction of the supporting colours there is a *weak*
        veto (0 = no weak vetoes: the fourth round). A point beside a limb is supported by
        views whose rays meet the body at different places, so a dark backdrop matches one
        of their colours by chance; a point of a lost part is seen by its supporters in
        its own colour, which the backdrop of a view that lost it matches
    weak_veto_fraction : a point survives at most this fraction of the views weakly
        vetoing it (as well as ``missed_fraction`` vetoing it). 0.1 and 0.15 were read off
        cases 8, 9 and 11: 0.25 halved their wrong pixels but cut dark/two-piece's mesh
        in two (3.97 -> 16.6 cm), 0.1 and 0.15 cut hard-light/mottled's extra pixels by a
        quarter with every mesh as good (docs/appearance.md). Off by default
        (``matching_fraction`` 0): on the sweep cases not used to choose them they made
        nine meshes 0.01-0.34 cm better and cost green-screen/backdrop a lower leg (4.23 ->
        5.59 cm, its skeleton rejected); a rule that loses a limb where it was not chosen
        is not shipped on
    visible_match_fraction : photo-consistency of the survivors that would add pixels
        (0 = off, the fifth round; docs/appearance.md, sixth round). A view that sees a
        survivor outside its silhouette, does not veto it and sees it near the front of
        its ray (``view_depth_voxels``) is consistent with it when its colour there matches
        at least this fraction (and at least one) of the colours of the supporting views
        that see the survivor first (no other survivor in front of it along their rays,
        within ``visible_depth_voxels``). A surface point's visible supporters see one
        colour up to gain (the same point); a slack point beside a limb is seen by them in
        front of different parts of the body. 0.1 against 0.25 (which cut dark/two-piece
        in two) was set on cases 8, 9, 11. Off after a cross-view fill (the pipeline)
    visible_depth_voxels : depth slack of "first along the ray", in finest voxels
    visible_tolerance_factor : the colour tolerance of that test, times ``colour_tolerance``
        (1.5 and 2 let the slack back: hard-light/mottled 5.6 -> 6.4 / 7.7 % extra)
    view_depth_voxels : a view judges the survivors within this depth (finest voxels) of
        the first one along its ray, and its pixel is added when any is consistent. 2 (only
        the one it sees first, the first form) lost a short body's raised hands behind a
        slack survivor; None (all of them) lets more slack through; 3 was set on cases 3,
        8, 9, 11 (docs/appearance.md, sixth round)
    min_median_band : the rule runs only when the median view has at least this fraction
        (of its own pixels) of band pixels like the person beside them; 0 = always. The
        default studio has none (0.00 %), the issue's mottled suit 3.5 %; the cases whose
        views the rule changes have 0.3 % or more (docs/appearance.md)
    """

    voxel_size: PositiveFloat = 0.02
    voxel_px: PositiveFloat | None = 1.0
    min_voxel_size: PositiveFloat = 0.005
    colour_tolerance: PositiveFloat = 12.0
    missed_fraction: Annotated[float, Field(ge=0, lt=1)] = 0.04
    min_support_fraction: Annotated[float, Field(gt=0, lt=1)] = 0.1
    support_erode_px: int = 1
    blur_sigma_px: float = 0.8
    min_views: Annotated[int, Field(ge=2)] = 16
    floor_step: float = 0.05
    levels: PositiveInt = 3
    min_median_added: float = 0.02
    hull_erode_px: int = 0
    band_m: PositiveFloat = 0.05
    matching_fraction: Annotated[float, Field(ge=0, lt=1)] = 0.0
    weak_veto_fraction: Annotated[float, Field(ge=0, lt=1)] = 0.15
    min_median_band: Annotated[float, Field(ge=0, lt=1)] = 0.001
    visible_match_fraction: Annotated[float, Field(ge=0, le=1)] = 0.1
    visible_depth_voxels: Annotated[float, Field(gt=0)] = 2.0
    visible_tolerance_factor: PositiveFloat = 1.0
    view_depth_voxels: PositiveFloat | None = 3.0


def camera_gains(
    plates: Mapping[str, np.ndarray],
    cameras: Sequence[CameraCalib],
    volume: VolumeBox,
    step: float = 0.05,
) -> dict[str, np.ndarray]:
    """Each camera's gain per channel relative to the rig's median, from the clean plates.

    Every camera sees the floor (z = 0) around the volume; the same floor point has the
    same colour in every view up to each camera's gain and white balance. The gain of a
    camera is the median over the floor points it sees of its plate colour divided by the
    median of all cameras' colours there.
    plates : camera id -> (H, W[, 3]) uint8
    returns : camera id -> (3,) float32 (1 where the floor gives nothing to compare)
    """
    xs = np.arange(volume.lo[0], volume.hi[0] + 1e-9, step)
    ys = np.arange(volume.lo[1], volume.hi[1] + 1e-9, step)
    grid = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)
    points = np.column_stack([grid, np.zeros(len(grid))]).astype(np.float32)
    colours = np.full((len(cameras), len(points), 3), np.nan, dtype=np.float32)
    for row, cam in enumerate(cameras):
        uv, _, valid = cam.project(points)
        col = np.clip(np.rint(uv[valid, 0]).astype(np.intp), 0, cam.width - 1)
        px_row = np.clip(np.rint(uv[valid, 1]).astype(np.intp), 0, cam.height - 1)
        # only the floor points' pixels are converted, not the whole plate
        colours[row, valid] = as_rgb_float(
            np.asarray(plates[cam.id])[px_row, col][None], "clean plate"
        )[0]
    seen = np.isfinite(colours[..., 0])
    enough = seen.sum(axis=0) >= max(2, len(cameras) // 4)
    reference = np.nanmedian(colours[:, enough], axis=0)
    gains: dict[str, np.ndarray] = {}
    for row, cam in enumerate(cameras):
        ratio = colours[row, enough] / np.maximum(reference, 1.0)
        ratio = ratio[np.isfinite(ratio[:, 0]) & (reference.min(axis=1) > 8.0)]
        gains[cam.id] = (
            np.median(ratio, axis=0).astype(np.float32)
            if len(ratio) >= 10
            else np.ones(3, np.float32)
        )
    return gains


class TakeGains:
    """:func:`camera_gains` once per take: the clean plates are fixed for a take, so the
    gains of the same plates (the same array objects, as a capture's worker holds them
    from frame to frame), cameras, volume and step are computed once.

    The last ``size`` results are kept with references to their plates, so an entry is
    only ever matched by the very arrays it was computed from (plates must not be changed
    in place).
    """

    def __init__(self, size: int = 2) -> None:
        self._size = size
        self._entries: list[tuple[tuple[object, ...], list[np.ndarray], dict[str, np.ndarray]]]
        self._entries = []
        self._lock = threading.Lock()
        self.computed = 0

    @staticmethod
    def _key(
        plates: Mapping[str, np.ndarray],
        cameras: Sequence[CameraCalib],
        volume: VolumeBox,
        step: float,
    ) -> tuple[object, ...]:
        cams = tuple(
            (c.id, c.K.tobytes(), c.dist.tobytes(), c.R.tobytes(), c.t.tobytes(), c.shape)
            + (id(plates[c.id]),)
            for c in cameras
        )
        return (step, tuple(volume.lo), tuple(volume.hi), cams)

    def __call__(
        self,
        plates: Mapping[str, np.ndarray],
        cameras: Sequence[CameraCalib],
        volume: VolumeBox,
        step: float = 0.05,
    ) -> dict[str, np.ndarray]:
        """:func:`camera_gains`, from the memo when these plates were seen before."""
        key = self._key(plates, cameras, volume, step)
        held = [plates[c.id] for c in cameras]
        with self._lock:
            for entry_key, entry_plates, gains in self._entries:
                same = all(a is b for a, b in zip(entry_plates, held, strict=True))
                if entry_key == key and same:
                    return gains
        gains = camera_gains(plates, cameras, volume, step)
        with self._lock:
            self.computed += 1
            self._entries = [(key, held, gains), *self._entries][: self._size]
        return gains


TAKE_GAINS = TakeGains()
"""The gains the pipeline uses: one computation per take and worker process."""


def median_band_gain(
    images: Mapping[str, np.ndarray],
    masks: Mapping[str, np.ndarray],
    cameras: Sequence[CameraCalib],
    gains: Mapping[str, np.ndarray],
    scales: Mapping[str, float],
    volume: VolumeBox,
    params: InformativeParams,
    noise_exponent: float = 0.5,
) -> float:
    """A cheap estimate, before any voxel work, of whether the rule would add anything.

    The rule adds a view's pixels outside its silhouette whose colour is like the
    person's there. In each view, the pixels in a band outside the silhouette (``band_m``
    at the volume's nearest depth) are compared with the nearest supporting pixel (inside
    the silhouette eroded by ``support_erode_px``), in the same gain-corrected, blurred
    colours and within the same tolerance as the rule; where the views already agree,
    every such pixel differs from the person beside it.
    returns : the median view's fraction (of its own pixels) of band pixels like the person
    """
    corners = np.array(np.meshgrid(*zip(volume.lo, volume.hi, strict=True))).reshape(3, -1).T
    fractions = []
    for cam in cameras:
        mask = np.asarray(masks[cam.id], dtype=bool)
        area = int(mask.sum())
        if area == 0:
            fractions.append(0.0)
            continue
        near = max(float(cam.to_camera(corners)[:, 2].min()), 0.3)
        band = max(int(np.ceil(params.band_m * cam.focal / near)), 1)
        rows, cols = np.nonzero(mask)
        pad = band + params.support_erode_px + 3
        top, left = max(int(rows.min()) - pad, 0), max(int(cols.min()) - pad, 0)
        bottom = min(int(rows.max()) + pad + 1, cam.height)
        right = min(int(cols.max()) + pad + 1, cam.width)
        window = mask[top:bottom, left:right].astype(np.uint8)
        support = window
        if params.support_erode_px > 0:
            r = params.support_erode_px
            kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
            support = np.asarray(cv2.erode(window, kernel))
        if not support.any():
            fractions.append(0.0)
            continue
        distance, labels = cv2.distanceTransformWithLabels(
            1 - support, cv2.DIST_L2, 3, labelType=cv2.DIST_LABEL_PIXEL
        )
        in_band = (window == 0) & (distance <= band)
        if not in_band.any():
            fractions.append(0.0)
            continue
        # each support pixel is its own label: the label -> its row and column
        sup_rows, sup_cols = np.nonzero(support)
        label_row = np.zeros(int(labels.max()) + 1, np.intp)
        label_col = np.zeros_like(label_row)
        label_row[labels[sup_rows, sup_cols]] = sup_rows
        label_col[labels[sup_rows, sup_cols]] = sup_cols
        colour = as_rgb_float(np.asarray(images[cam.id])[top:bottom, left:right])
        if params.blur_sigma_px > 0:
            s = params.blur_sigma_px
            colour = cv2.GaussianBlur(colour, (0, 0), sigmaX=s, sigmaY=s)
        colour = colour / np.maximum(gains[cam.id], 1e-3)[None, None, :]
        band_rows, band_cols = np.nonzero(in_band)
        nearest = labels[band_rows, band_cols]
        diff = colour[band_rows, band_cols] - colour[label_row[nearest], label_col[nearest]]
        tolerance = params.colour_tolerance * float(scales.get(cam.id, 1.0)) ** noise_exponent
        similar = int((channel_dot(diff, diff) <= np.float32(tolerance**2)).sum())
        fractions.append(similar / area)
    return float(np.median(fractions)) if fractions else 0.0


@dataclass
class _ViewArrays:
    """One view's inputs to the rule, gain-corrected colours in reference units."""

    camera: CameraCalib
    mask: np.ndarray
    support: np.ndarray
    colour_source: np.ndarray
    colour: np.ndarray
    tolerance: float
    nearest_depth: float


def _prepare(
    images: Mapping[str, np.ndarray],
    masks: Mapping[str, np.ndarray],
    cameras: Sequence[CameraCalib],
    gains: Mapping[str, np.ndarray],
    scales: Mapping[str, float],
    volume: VolumeBox,
    params: InformativeParams,
    noise_exponent: float,
) -> list[_ViewArrays]:
    corners = np.array(np.meshgrid(*zip(volume.lo, volume.hi, strict=True))).reshape(3, -1).T
    kernel = None
    if params.support_erode_px > 0:
        r = params.support_erode_px
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    out = []
    for cam in cameras:
        mask = np.asarray(masks[cam.id], dtype=bool)
        support = mask
        if kernel is not None:
            support = np.asarray(cv2.erode(mask.astype(np.uint8), kernel)).astype(bool)
        colour = as_rgb_float(images[cam.id])
        if params.blur_sigma_px > 0:
            s = params.blur_sigma_px
            colour = cv2.GaussianBlur(colour, (0, 0), sigmaX=s, sigmaY=s)
        colour = colour / np.maximum(gains[cam.id], 1e-3)[None, None, :]
        tolerance = params.colour_tolerance * float(scales.get(cam.id, 1.0)) ** noise_exponent
        near = max(float(cam.to_camera(corners)[:, 2].min()), 0.3)
        flat = colour.reshape(-1, 3).astype(np.float32)
        out.append(_ViewArrays(cam, mask, support, support, flat, tolerance, near))
    return out


def _lookup(
    views: Sequence[_ViewArrays], points: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per view and point: seen, inside the silhouette, supporting, a source of the
    person's colour, the colour.

    points : (N, 3) float32 -> (V, N) bool x 4, (V, N, 3) float32
    """
    n_views, n = len(views), len(points)
    seen = np.zeros((n_views, n), dtype=bool)
    inside = np.zeros((n_views, n), dtype=bool)
    support = np.zeros((n_views, n), dtype=bool)
    source = np.zeros((n_views, n), dtype=bool)
    colour = np.zeros((n_views, n, 3), dtype=np.float32)
    for row, view in enumerate(views):
        cam = view.camera
        uv, _, valid = cam.project(points)
        index = np.flatnonzero(valid)
        col = np.clip(np.rint(uv[index, 0]).astype(np.intp), 0, cam.width - 1)
        px_row = np.clip(np.rint(uv[index, 1]).astype(np.intp), 0, cam.height - 1)
        flat = px_row * cam.width + col
        seen[row, index] = True
        inside[row, index] = view.mask.ravel()[flat]
        support[row, index] = view.support.ravel()[flat]
        source[row, index] = view.colour_source.ravel()[flat]
        colour[row, index] = view.colour[flat]
    return seen, inside, support, source, colour


def _vetoes(
    seen: np.ndarray,
    inside: np.ndarray,
    source: np.ndarray,
    colour: np.ndarray,
    tolerances: np.ndarray,
    points_at_risk: np.ndarray | None = None,
    matching_fraction: float = 0.0,
) -> tuple[np.ndarray, np.ndarray | None]:
    """(V, N) bool: the view sees the point outside its silhouette, in a colour unlike
    every colour the supporting views record there (tolerances : (V,) grey levels); and,
    with ``matching_fraction`` > 0, the weak vetoes: unlike all but fewer than that
    fraction of them (None otherwise). Every veto is a weak veto.

    Only the pairs of a view that sees the point outside its silhouette are compared (a
    view inside cannot veto); ``points_at_risk`` : (N,) bool limits them further to those
    points (the others are left unvetoed).
    """
    candidate = seen & ~inside
    if points_at_risk is not None:
        candidate &= points_at_risk[None, :]
    # the candidate pairs grouped by point, so that each supporting view visits only the
    # pairs of the points it supports
    point_of, view_of = np.nonzero(candidate.T)
    out = np.zeros(seen.shape, dtype=bool)
    weak = np.zeros(seen.shape, dtype=bool) if matching_fraction > 0 else None
    if len(view_of) == 0:
        return out, weak
    per_point = np.bincount(point_of, minlength=seen.shape[1])
    first = np.cumsum(per_point) - per_point
    own = colour[view_of, point_of]
    # the least squared distance to a supporting colour; its root is the least distance
    nearest = np.full(len(view_of), np.inf, dtype=np.float32)
    matches = np.zeros(len(view_of), dtype=np.int32)
    squared = tolerances[view_of] ** 2
    for row in range(seen.shape[0]):
        points = np.flatnonzero(source[row] & (per_point > 0))
        if len(points) == 0:
            continue
        counts = per_point[points]
        ends = np.cumsum(counts)
        pairs = np.repeat(first[points] - ends + counts, counts) + np.arange(ends[-1])
        diff = own[pairs] - colour[row, point_of[pairs]]
        distance = channel_dot(diff, diff)
        nearest[pairs] = np.minimum(nearest[pairs], distance)
        if weak is not None:
            matches[pairs] += distance <= squared[pairs]
    out[view_of, point_of] = np.sqrt(nearest) > tolerances[view_of]
    if weak is not None:
        needed = np.maximum(np.ceil(matching_fraction * source.sum(axis=0)), 1)
        weak[view_of, point_of] = matches < needed[point_of]
    return out, weak


def _grown(views: Sequence[_ViewArrays], size: float) -> list[_ViewArrays]:
    """The views with their silhouettes and supports grown by the half-diagonal of a cell
    of edge ``size`` (at the nearest depth of the volume): a coarse cell is then outside a
    silhouette only where all of it is."""
    out = []
    for view in views:
        cam = view.camera
        reach = int(np.ceil(size * np.sqrt(3.0) / 2.0 * cam.focal / view.nearest_depth))
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * reach + 1,) * 2)
        mask = np.asarray(cv2.dilate(view.mask.astype(np.uint8), kernel)).astype(bool)
        support = np.asarray(cv2.dilate(view.support.astype(np.uint8), kernel)).astype(bool)
        out.append(replace(view, mask=mask, support=support))
    return out


def _survivors(
    views: Sequence[_ViewArrays],
    points: np.ndarray,
    min_support: int,
    max_vetoes: int,
    with_vetoes: bool = True,
    matching_fraction: float = 0.0,
    max_weak_vetoes: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """The points (N, 3) float32 that enough views support and few veto (at most
    ``max_vetoes``, and with ``matching_fraction`` > 0 at most ``max_weak_vetoes`` weak
    vetoes), and for each of them which views vetoed it: (M, 3) float32, (V, M) bool
    (``with_vetoes`` False: only the vetoes that decide a point are computed, the others
    read False)."""
    tolerances = np.array([v.tolerance for v in views], dtype=np.float32)
    kept, vetoed_by = [], []
    for start in range(0, len(points), _CHUNK):
        chunk = points[start : start + _CHUNK]
        seen, inside, support, source, colour = _lookup(views, chunk)
        enough = support.sum(axis=0) >= min_support
        seen, inside, source = seen[:, enough], inside[:, enough], source[:, enough]
        # a point seen outside by at most max_vetoes views survives whatever its colours
        at_risk = None
        if not with_vetoes:
            at_risk = (seen & ~inside).sum(axis=0) > min(max_vetoes, max_weak_vetoes)
        vetoes, weak = _vetoes(
            seen, inside, source, colour[:, enough], tolerances, at_risk, matching_fraction
        )
        keep = vetoes.sum(axis=0) <= max_vetoes
        if weak is not None:
            keep &= weak.sum(axis=0) <= max_weak_vetoes
        kept.append(chunk[enough][keep])
        vetoed_by.append(vetoes[:, keep])
    if not kept:
        return np.zeros((0, 3), np.float32), np.zeros((len(views), 0), bool)
    return np.concatenate(kept), np.concatenate(vetoed_by, axis=1)


def _children(points: np.ndarray, size: float) -> np.ndarray:
    """The 8 centres of edge ``size / 2`` in each cell of edge ``size``: (8 N, 3) float32."""
    offsets = (np.indices((2, 2, 2)).reshape(3, -1).T - 0.5) * (size / 2.0)
    return (points[:, None, :] + offsets[None].astype(np.float32)).reshape(-1, 3)


def _tested_pixels(points: np.ndarray, cam: CameraCalib, size: float) -> np.ndarray:
    """The pixels the voxel centres ``points`` project to: (H, W) bool, closed where the
    voxels of edge ``size`` are wider than a pixel (so that they tile the image)."""
    out = np.zeros(cam.shape, np.uint8)
    if len(points) == 0:
        return out.astype(bool)
    uv, depth, valid = cam.project(points)
    if not valid.any():
        return out.astype(bool)
    col = np.clip(np.rint(uv[valid, 0]).astype(np.intp), 0, cam.width - 1)
    row = np.clip(np.rint(uv[valid, 1]).astype(np.intp), 0, cam.height - 1)
    out[row, col] = 1
    radius = int(size * cam.focal / float(np.min(depth[valid])) / 2.0)
    if radius > 0:
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1,) * 2)
        out = np.asarray(cv2.morphologyEx(out, cv2.MORPH_CLOSE, kernel))
    return out.astype(bool)


def depth_behind_first(
    cameras: Sequence[CameraCalib], points: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per camera and point: the flat pixel it projects to (-1 unseen) and how far behind
    the first of ``points`` along that pixel's ray it lies (metres; inf unseen).

    points : (N, 3) float32 -> (C, N) intp, (C, N) float
    """
    pixel = np.full((len(cameras), len(points)), -1, dtype=np.intp)
    behind = np.full((len(cameras), len(points)), np.inf)
    for row, cam in enumerate(cameras):
        uv, depth, valid = cam.project(points)
        index = np.flatnonzero(valid)
        col = np.clip(np.rint(uv[index, 0]).astype(np.intp), 0, cam.width - 1)
        px_row = np.clip(np.rint(uv[index, 1]).astype(np.intp), 0, cam.height - 1)
        flat = px_row * cam.width + col
        nearest = np.full(cam.width * cam.height, np.inf, dtype=np.float32)
        np.minimum.at(nearest, flat, depth[index].astype(np.float32))
        pixel[row, index] = flat
        behind[row, index] = depth[index] - nearest[flat]
    return pixel, behind


def front_pixels(
    cameras: Sequence[CameraCalib], points: np.ndarray, slack: float
) -> tuple[np.ndarray, np.ndarray]:
    """Per camera and point: the flat pixel it projects to (-1 unseen) and whether it is
    first along that pixel's ray among ``points`` (within ``slack`` metres of depth).

    points : (N, 3) float32 -> (C, N) intp, (C, N) bool
    """
    pixel, behind = depth_behind_first(cameras, points)
    return pixel, behind <= slack


def _photo_consistent(
    views: Sequence[_ViewArrays],
    points: np.ndarray,
    vetoed: np.ndarray,
    params: InformativeParams,
) -> np.ndarray:
    """(V, N) bool: the survivors ``points`` (N, 3) float32 that may add pixels to each
    view (``vetoed`` : (V, N) bool, the views' vetoes).

    A view that sees a point outside its silhouette without vetoing it, within
    ``view_depth_voxels`` of the first survivor along its ray, is *consistent* with it
    when the colour it records there matches (within ``visible_tolerance_factor`` times
    its tolerance) at least ``visible_match_fraction`` of the colours of the supporting
    views that see the point first (no other survivor in front of it along their rays,
    within ``visible_depth_voxels``); any colour when none does. The points inside a
    view's silhouette add nothing but close its tested pixels.
    """
    seen, inside, _, source, colour = _lookup(views, points)
    _, behind = depth_behind_first([v.camera for v in views], points)
    visible = source & (behind <= params.visible_depth_voxels * params.voxel_size)
    factor = params.visible_tolerance_factor
    tolerances = np.array([v.tolerance * factor for v in views], dtype=np.float32)
    judged = seen & ~inside & ~vetoed
    if params.view_depth_voxels is not None:
        judged &= behind <= params.view_depth_voxels * params.voxel_size
    out = seen & inside
    for row in range(len(views)):
        candidates = np.flatnonzero(judged[row])
        if len(candidates) == 0:
            continue
        diff = colour[:, candidates] - colour[row, candidates][None]
        close = channel_dot(diff, diff) <= np.float32(tolerances[row] ** 2)
        by = visible[:, candidates]
        total = by.sum(axis=0)
        matches = (close & by).sum(axis=0)
        needed = np.maximum(np.ceil(params.visible_match_fraction * total), 1)
        out[row, candidates] = (total == 0) | (matches >= needed)
    return out


@dataclass(frozen=True)
class InformativeResult:
    """What the rule did.

    masks : camera id -> (H, W) bool, the silhouettes with what the other views vouch for
    added : camera id -> pixels added to that view
    survivors : (N, 3) float32, centres of the voxels that survived
    median_gain : what the median view would gain, a fraction of its own pixels (the
        masks change only from ``min_median_added`` up); NaN when the band said no
    band_gain : :func:`median_band_gain`, the estimate made before the voxel work (the
        rule runs from ``min_median_band`` up)
    """

    masks: dict[str, np.ndarray]
    added: dict[str, int]
    survivors: np.ndarray
    median_gain: float = 0.0
    band_gain: float = float("nan")


def at_resolution(
    params: InformativeParams, cameras: Sequence[CameraCalib], volume: VolumeBox
) -> InformativeParams:
    """``params`` with the finest voxel for these cameras' images (``voxel_px``): halved,
    with one level more, while it is wider than ``voxel_px`` pixels at the cameras' median
    distance to the volume's centre and not below ``min_voxel_size``."""
    if params.voxel_px is None or not cameras:
        return params
    centre = 0.5 * (np.asarray(volume.lo, float) + np.asarray(volume.hi, float))
    widths = []
    for cam in cameras:
        _, depth, valid = cam.project(centre[None, :])
        if valid[0] and depth[0] > 0:
            widths.append(cam.focal / float(depth[0]))
    if not widths:
        return params
    pixel_m = 1.0 / float(np.median(widths))
    size, levels = params.voxel_size, params.levels
    while size / 2 >= params.min_voxel_size and size > params.voxel_px * pixel_m:
        size, levels = size / 2, levels + 1
    if size == params.voxel_size:
        return params
    return replace(params, voxel_size=size, levels=levels)


def informative_silhouettes(
    images: Mapping[str, np.ndarray],
    masks: Mapping[str, np.ndarray],
    cameras: Sequence[CameraCalib],
    volume: VolumeBox,
    gains: Mapping[str, np.ndarray],
    scales: Mapping[str, float],
    params: InformativeParams | None = None,
    noise_exponent: float = 0.5,
    hull_params: HullParams | None = None,
) -> InformativeResult:
    """Every view's silhouette plus the points no informative view vetoes (module doc).

    images : camera id -> (H, W[, 3]) uint8, the frame
    masks : camera id -> (H, W) bool, the views' own silhouettes
    cameras : the cameras of ``masks``
    gains : camera id -> (3,) float, from :func:`camera_gains`
    scales : camera id -> noise factor (``silhouette.noise_scale``); the tolerance grows
        as ``scale ** noise_exponent``, as the silhouette thresholds do
    returns : :class:`InformativeResult` (the masks unchanged with too few views)
    """
    hull_params = hull_params or HullParams(voxel_size=0.01)
    cameras = [cam for cam in cameras if cam.id in masks]
    params = at_resolution(params or InformativeParams(), cameras, volume)
    if len(cameras) < params.min_views:
        return InformativeResult(dict(masks), {}, np.zeros((0, 3), np.float32))
    band = float("nan")
    if params.min_median_band > 0:
        band = median_band_gain(
            images, masks, cameras, gains, scales, volume, params, noise_exponent
        )
        if band < params.min_median_band:
            return InformativeResult(
                dict(masks), {}, np.zeros((0, 3), np.float32), float("nan"), band
            )
    views = _prepare(images, masks, cameras, gains, scales, volume, params, noise_exponent)
    n_views = len(views)
    min_support = max(2, int(np.ceil(params.min_support_fraction * n_views)))
    max_vetoes = int(params.missed_fraction * n_views)
    weak_rule = (params.matching_fraction, int(params.weak_veto_fraction * n_views))
    size = params.voxel_size * 2 ** (params.levels - 1)
    lo, hi = np.asarray(volume.lo), np.asarray(volume.hi)
    shape = np.maximum(np.ceil((hi - lo) / size).astype(int), 1)
    index = np.indices(tuple(shape)).reshape(3, -1).T
    points = (lo + (index + 0.5) * size).astype(np.float32)
    # coarse cells are judged on silhouettes grown by their size: kept where any part of
    # them may survive; only the finest level decides
    for _ in range(params.levels - 1):
        points, _ = _survivors(
            _grown(views, size), points, min_support, max_vetoes, False, *weak_rule
        )
        points = _children(points, size)
        size /= 2.0
    kept, vetoed = _survivors(views, points, min_support, max_vetoes, True, *weak_rule)
    grown: dict[str, np.ndarray] = {}
    for row, view in enumerate(views):
        # a survivor's centre outside this view's silhouette that the view did not veto is
        # a pixel whose colour looks like the person there: uninformative
        tested = _tested_pixels(kept[~vetoed[row]], view.camera, params.voxel_size)
        grown[view.camera.id] = tested & ~view.mask
    out: dict[str, np.ndarray] = dict(masks)
    added: dict[str, int] = {}
    gain = float(
        np.median([float(grown[v.camera.id].sum()) / max(int(v.mask.sum()), 1) for v in views])
    )
    if gain < params.min_median_added:
        return InformativeResult(out, added, kept, gain, band)
    if params.visible_match_fraction > 0 and len(kept):
        # the gate above decides whether the views disagree (on every survivor a view
        # did not veto); what is added is only what the views that see it first vouch for
        adds = _photo_consistent(views, kept, vetoed, params)
        for row, view in enumerate(views):
            tested = _tested_pixels(kept[adds[row]], view.camera, params.voxel_size)
            grown[view.camera.id] = tested & ~view.mask
    # the uninformative pixels are added only where the hull of the grown silhouettes
    # projects: a part survives there only if no more views than the hull tolerates
    # could see it was not there
    hull_views = [
        SilhouetteView(v.camera, signed_distance(v.mask | grown[v.camera.id])) for v in views
    ]
    try:
        hull = visual_hull(hull_views, volume, hull_params)
    except ReconstructionError:
        return InformativeResult(out, added, kept, gain, band)
    kernel = None
    if params.hull_erode_px > 0:
        r = params.hull_erode_px
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    for view in views:
        vouched = hull_projection(hull, view.camera)
        if kernel is not None:
            vouched = np.asarray(cv2.erode(vouched.astype(np.uint8), kernel)).astype(bool)
        extra = grown[view.camera.id] & vouched
        if extra.any():
            out[view.camera.id] = view.mask | extra
            added[view.camera.id] = int(extra.sum())
    return InformativeResult(out, added, kept, gain, band)
