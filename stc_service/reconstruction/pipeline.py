"""One frame set in, one closed body mesh out (world metres), with statistics and timings.

Stages (each timed): ``silhouettes`` (background subtraction per view), ``hull``
(coarse-to-fine visual hull), ``refinement`` (photo-consistency carving), ``poisson``
(surface points, normalisation, down-sampling, Poisson, crop, body component). A frame
that cannot be reconstructed raises :class:`ReconstructionError` with a
:class:`FailureReason`; the caller records it and goes on with the next frame.

Views: a camera with no image in the frame set is *missing* (tolerated: the hull needs
``hull.min_views`` views and lets every voxel fall outside ``hull.max_missed_views``
silhouettes). An image that is there but unusable (wrong size or type, no clean plate, a
"silhouette" covering most of the picture: noise, a blown exposure, another scene) is
*bad*: by default up to ``max_dropped_views`` such views are dropped like missing ones and
recorded (one broken transfer out of 50 views must not lose the frame); strict
``on_bad_view="fail"`` fails the frame with ``CORRUPTED_IMAGE`` instead.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from stc_service.reconstruction.boundary import BoundaryParams, decided_outline, large_enough
from stc_service.reconstruction.calib import CameraCalib
from stc_service.reconstruction.coarse_to_fine import (
    CoarseToFineParams,
    WindowSilhouette,
    coarse_to_fine_silhouettes,
    sampled_garbled_fraction,
)
from stc_service.reconstruction.consistency import ConsistencyParams, check_hull
from stc_service.reconstruction.errors import FailureReason, ReconstructionError
from stc_service.reconstruction.fast_appearance import views_disagree
from stc_service.reconstruction.fill import FillParams, fill_from_views
from stc_service.reconstruction.hull import (
    HullParams,
    SilhouetteView,
    VolumeBox,
    VoxelField,
    visual_hull,
)
from stc_service.reconstruction.informative import (
    TAKE_GAINS,
    InformativeParams,
    informative_silhouettes,
)
from stc_service.reconstruction.marching import MarchingParams, marching_mesh
from stc_service.reconstruction.mesh import (
    MeshParams,
    UnitBox,
    crop_to_support,
    is_watertight,
    poisson_mesh,
    surface_points,
)
from stc_service.reconstruction.outline import OutlineParams, refined_outline
from stc_service.reconstruction.refine import RefineParams, carved_field, colour_views, space_carve
from stc_service.reconstruction.shadow import (
    FloorShadowParams,
    body_projections,
    floor_shadow,
    shadow_allowed,
    shadow_like,
)
from stc_service.reconstruction.shadow_carving import ShadowCarvingParams, shadow_carved
from stc_service.reconstruction.silhouette import (
    SilhouetteError,
    SilhouetteParams,
    foreground_score,
    noise_scale,
    signed_distance,
    silhouette,
)
from stc_service.reconstruction.trim import TrimParams, trim_to_views
from stc_service.reconstruction.usage import StageUsage, ThreadUsage
from stc_service.reconstruction.vouched import vouched_pixels

STAGES: tuple[str, ...] = ("silhouettes", "hull", "refinement", "poisson")
"""The timed stages; ``poisson`` is the meshing stage, whichever ``mesher`` runs it."""


@dataclass(frozen=True)
class ReconstructionParams:
    """Everything a frame's reconstruction runs with (picklable, for remote workers).

    volume : the capture volume (the rig's ``volume`` box); the hull lives inside it
    unit_box : the normalisation of the method; None = the volume's (one for the rig, so
        every frame of a sequence shares it)
    refine : photo-consistency refinement settings; None skips the refinement
    on_bad_view : "drop" (default: a bad image is left out like a missing view, up to
        ``max_dropped_views``, and recorded in ``FrameStats.views_dropped``) or "fail"
        (strict: the frame fails)
    max_silhouette_fraction : a silhouette covering more of its image than this marks
        the image as bad
    floor_shadow : the multi-view floor-shadow vote (``shadow.py``); None = the colour
        model alone decides what is a shadow (any darker pixel of the plate's hue)
    adapt_noise : scale each camera's thresholds by its noise, measured on frame - plate
    consistency : the hull-collapse check; None skips it
    fill : cross-view filling of the silhouettes (``fill.py``); None skips it
    fill_only_on_collapse : reconstruct without the filling first and fill only when that
        hull collapses (``HULL_COLLAPSED``), with the tolerances of
        ``fill.collapse_fractions`` in turn (``reconstruction_attempts``): always filling
        fuses arms held at the sides into the trunk at 1/8 scale and adds 0.6 % wrong pixels
        in the default studio, while the filling is what rescues a suit of the backdrop's
        hue (docs/appearance.md)
    coarse_to_fine : silhouettes from a two-level image pyramid, full resolution only on a
        window around the person (``coarse_to_fine.py``); None = every stage on the whole
        image. A frame that needs the cross-view fill is segmented on the whole image, and
        so is one whose windows the colour-informed step's band gate opens on
        (``CoarseToFineParams.redo_where_views_disagree``, ``fast_appearance.py``).
    mesher : "poisson" (the method's screened Poisson on the hull's surface points) or
        "marching" (marching cubes on the hull's field and Taubin smoothing,
        ``marching.py``; docs/performance.md has both measured)
    marching : the marching-cubes mesher's settings
    threads : the coarse-to-fine silhouettes, the floor-shadow vote and the hull's points
        on this many threads (``parallel.py``: the same mesh, one frame sooner on a
        machine with that many idle cores); 1 on a worker that already runs one frame per
        core
    trim : trimming each view's shadow-like pixels to what the other views vouch for
    informative : carving only where a view could tell the person from its backdrop
        (``informative.py``), the last step of the whole-image silhouettes; None = off
        (the fast path's windowed silhouettes do not run it: where its band gate opens on
        the windows, they are made again on the whole images, ``fast_appearance.py``)
    outline : removing each silhouette's plate-like rim pixels and adding the pixels next
        to it that look like the person beside them (``outline.py``), after
        ``informative``, where that changed a view (``OutlineParams.only_disagreeing``), and
        not after a cross-view fill; None = off (the sixth round; docs/appearance.md,
        seventh round)
    boundary : each silhouette's outline pixels decided by their colour, the plate's or the
        person's beside them (``boundary.py``), last, where ``informative`` changed a view
        (``BoundaryParams.only_disagreeing``) and not after a cross-view fill; None = off, the
        default: with ``informative_hull`` cutting the rule's hull to the volume it thinned
        dark/two-piece's black legs away at 1/4 (1.47 -> 14.07 cm; docs/appearance.md, ninth
        round), so it is opt-in until it keeps thin parts (docs/appearance-silhouettes.md)
    shadow_carving : after a cross-view fill (a frame whose views could not tell the
        person from the backdrop), carving the points that stand where the floor shows
        the key light passing (``shadow_carving.py``); None = off
    informative_hull : the hull ``informative`` vouches with (1 cm as its own default); its
        parts on the volume's sides are cut, not a reason to add nothing
        (``HullParams.beyond_volume``; docs/appearance-cases.md); None = the rule's own
    """

    silhouette: SilhouetteParams = field(default_factory=SilhouetteParams)
    hull: HullParams = field(default_factory=HullParams)
    refine: RefineParams | None = field(default_factory=RefineParams)
    mesh: MeshParams = field(default_factory=MeshParams)
    volume: VolumeBox = field(default_factory=VolumeBox)
    unit_box: UnitBox | None = None
    on_bad_view: Literal["fail", "drop"] = "drop"
    max_dropped_views: int = 3
    max_silhouette_fraction: float = 0.6
    floor_shadow: FloorShadowParams | None = field(default_factory=FloorShadowParams)
    adapt_noise: bool = True
    consistency: ConsistencyParams | None = field(default_factory=ConsistencyParams)
    fill: FillParams | None = field(default_factory=FillParams)
    fill_only_on_collapse: bool = True
    coarse_to_fine: CoarseToFineParams | None = None
    mesher: Literal["poisson", "marching"] = "poisson"
    marching: MarchingParams = field(default_factory=MarchingParams)
    trim: TrimParams | None = field(default_factory=TrimParams)
    threads: int = 1
    informative: InformativeParams | None = field(default_factory=InformativeParams)
    outline: OutlineParams | None = field(default_factory=OutlineParams)
    shadow_carving: ShadowCarvingParams | None = field(default_factory=ShadowCarvingParams)
    informative_hull: HullParams | None = field(
        default_factory=lambda: HullParams(voxel_size=0.01, beyond_volume="cut")
    )
    boundary: BoundaryParams | None = None

    def __post_init__(self) -> None:
        if self.on_bad_view not in ("fail", "drop"):
            raise ValueError(f"on_bad_view must be 'fail' or 'drop', got {self.on_bad_view!r}")
        if self.mesher not in ("poisson", "marching"):
            raise ValueError(f"mesher must be 'poisson' or 'marching', got {self.mesher!r}")
        if self.threads < 1:
            raise ValueError(f"threads must be >= 1, got {self.threads}")
        if self.max_dropped_views < 0 or not 0 < self.max_silhouette_fraction <= 1:
            raise ValueError("max_dropped_views >= 0 and max_silhouette_fraction in (0, 1]")


FAST_CONSISTENCY_LEVELS = 3
"""The fast path's loose hulls: 16 cm cells first, 4 cm only near their surface."""


def fast_params(base: ReconstructionParams | None = None) -> ReconstructionParams:
    """``base`` on the fast full-resolution path: coarse-to-fine silhouettes, marching
    cubes instead of Poisson, no photo-consistency refinement (it measured no change on
    bodies; docs/performance.md), the collapse check's loose hulls coarse to fine."""
    base = base or ReconstructionParams()
    consistency = base.consistency
    if consistency is not None:
        consistency = replace(consistency, levels=FAST_CONSISTENCY_LEVELS)
    return replace(
        base,
        refine=None,
        coarse_to_fine=CoarseToFineParams(),
        mesher="marching",
        consistency=consistency,
    )


@dataclass(frozen=True)
class FrameStats:
    """What happened to one frame.

    views_used : cameras whose silhouettes went into the hull
    views_missing : cameras of the rig without an image in the frame set
    views_dropped : camera id -> why its image was not used (``on_bad_view="drop"``)
    views_touching_border : cameras whose silhouette touches the image border (the person
        may leave their field of view)
    counts : sizes along the way (hull voxels, carved voxels, surface points, ...)
    watertight : the output mesh is closed and consistently oriented
    """

    views_used: tuple[str, ...]
    views_missing: tuple[str, ...]
    views_dropped: Mapping[str, str]
    views_touching_border: tuple[str, ...]
    counts: Mapping[str, float]
    watertight: bool


@dataclass(frozen=True)
class FrameMesh:
    """The body mesh of one frame.

    vertices : (V, 3) float64, world metres
    faces : (F, 3) int64, outward-facing triangles
    stats : :class:`FrameStats`
    timings : seconds by stage (``STAGES``) and ``total``
    cpu_s : the calling thread's CPU seconds, minor_faults : its minor page faults, by the
        same stages (``usage.py``)
    """

    vertices: np.ndarray
    faces: np.ndarray
    stats: FrameStats
    timings: Mapping[str, float]
    cpu_s: Mapping[str, float] = field(default_factory=dict)
    minor_faults: Mapping[str, float] = field(default_factory=dict)


def _bad(message: str) -> ReconstructionError:
    return ReconstructionError(FailureReason.CORRUPTED_IMAGE, message)


def _check_image(cam: CameraCalib, image: np.ndarray, what: str) -> str | None:
    """Why ``image`` cannot be used with ``cam`` (None if it can)."""
    image = np.asarray(image)
    if image.dtype != np.uint8:
        return f"{what} of camera {cam.id} has pixel type {image.dtype}, expected uint8"
    if image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] != 3):
        return f"{what} of camera {cam.id} has shape {image.shape}, expected (H, W[, 3])"
    if image.shape[:2] != cam.shape:
        return (
            f"{what} of camera {cam.id} is {image.shape[1]}x{image.shape[0]}, its calibration "
            f"says {cam.width}x{cam.height}"
        )
    return None


GARBLED_STEP = 96
"""Grey-level jump to both the right and the lower neighbour that marks a pixel as noise."""
MAX_GARBLED_FRACTION = 0.05


def garbled_fraction(image: np.ndarray) -> float:
    """Fraction of pixels that jump by more than ``GARBLED_STEP`` to both neighbours.

    Random bytes from a broken transfer do so on about 70 % of their pixels; a rendered or
    real image only on the corners of sharp edges (sim-50 views: at most 0.05 %).
    """
    px = np.asarray(image, dtype=np.int16)
    if px.ndim == 2:
        px = px[..., None]
    right = np.abs(np.diff(px, axis=1))[:-1].max(axis=2)
    down = np.abs(np.diff(px, axis=0))[:, :-1].max(axis=2)
    return float(np.mean((right > GARBLED_STEP) & (down > GARBLED_STEP)))


def _touches_border(mask: np.ndarray) -> bool:
    return bool(mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any())


def _drop_or_fail(
    cam: CameraCalib, problem: str, params: ReconstructionParams, dropped: dict[str, str]
) -> None:
    """Record an unusable view, or fail the frame (``on_bad_view``)."""
    if params.on_bad_view == "fail":
        raise _bad(problem + "; fix the file, or leave on_bad_view at 'drop'")
    dropped[cam.id] = problem
    if len(dropped) > params.max_dropped_views:
        raise _bad(
            f"{len(dropped)} unusable images (more than max_dropped_views="
            f"{params.max_dropped_views}): " + "; ".join(dropped.values())
        )


def _usable_views(
    images: Mapping[str, np.ndarray],
    backgrounds: Mapping[str, np.ndarray],
    cameras: Sequence[CameraCalib],
    params: ReconstructionParams,
    dropped: dict[str, str],
    garbled: Callable[[np.ndarray], float],
) -> list[CameraCalib]:
    """The cameras whose image and clean plate pass the checks; the others are dropped (or
    fail the frame, ``on_bad_view="fail"``). ``garbled`` measures an image's fraction of
    pixel noise (the whole image, or sampled rows on the fast path)."""
    usable: list[CameraCalib] = []
    for cam in cameras:
        problem = _check_image(cam, images[cam.id], "image")
        if problem is None and cam.id not in backgrounds:
            problem = f"no clean plate for camera {cam.id}"
        if problem is None:
            problem = _check_image(cam, backgrounds[cam.id], "clean plate")
        if problem is None and (noise := garbled(images[cam.id])) > MAX_GARBLED_FRACTION:
            problem = (
                f"camera {cam.id}: {100 * noise:.0f}% of the image is pixel noise "
                "(a broken transfer: check the link and the packet size)"
            )
        if problem is not None:
            _drop_or_fail(cam, problem, params, dropped)
            continue
        usable.append(cam)
    return usable


def silhouettes_of(
    images: Mapping[str, np.ndarray],
    backgrounds: Mapping[str, np.ndarray],
    cameras: Sequence[CameraCalib],
    params: ReconstructionParams,
    dropped: dict[str, str],
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Silhouettes and their signed distances of the usable views.

    First every image is checked; then each camera's noise is measured on frame - plate,
    the floor shadow is voted on by all usable views together, and each view is segmented
    with its noise-scaled thresholds and the pixels where a shadow may be.
    returns : masks, camera id -> (H, W) bool; signed distances, camera id -> (H, W) float32
    dropped : filled with camera id -> why its view is not used (``on_bad_view="drop"``)
    """
    usable = _usable_views(images, backgrounds, cameras, params, dropped, garbled_fraction)
    scales = {
        cam.id: noise_scale(images[cam.id], backgrounds[cam.id]) if params.adapt_noise else 1.0
        for cam in usable
    }
    shadow = None
    if params.floor_shadow is not None and len(usable) >= params.floor_shadow.min_views:
        shadow = floor_shadow(
            {c.id: images[c.id] for c in usable},
            backgrounds,
            usable,
            params.volume,
            scales,
            params.floor_shadow,
        )
    masks: dict[str, np.ndarray] = {}
    sdfs: dict[str, np.ndarray] = {}
    allowed_of: dict[str, np.ndarray | None] = {}
    for cam in usable:
        problem = None
        allowed = None
        if shadow is not None:
            allowed = shadow_allowed(
                cam, images[cam.id], backgrounds[cam.id], shadow, params.floor_shadow
            )
        allowed_of[cam.id] = allowed
        mask = None
        try:
            mask = silhouette(
                images[cam.id],
                backgrounds[cam.id],
                params.silhouette.scaled(scales[cam.id]),
                allowed,
            )
        except SilhouetteError as exc:
            problem = f"camera {cam.id}: {exc}"
        if mask is not None and mask.mean() > params.max_silhouette_fraction:
            problem = (
                f"camera {cam.id}: {100 * mask.mean():.0f}% of the image differs from the clean "
                "plate (noise, exposure or a different scene)"
            )
        if problem is not None:
            _drop_or_fail(cam, problem, params, dropped)
            continue
        assert mask is not None
        masks[cam.id] = mask
        sdfs[cam.id] = signed_distance(mask)
    if shadow is not None and params.floor_shadow is not None:
        _second_pass(images, backgrounds, usable, params, scales, masks, sdfs, allowed_of)
    added = 0
    if params.fill is not None and len(masks) >= max(params.fill.min_views, params.hull.min_views):
        filled = [cam for cam in usable if cam.id in masks]

        def evidence(cam_id: str) -> np.ndarray:
            score = foreground_score(
                images[cam_id], backgrounds[cam_id], params.silhouette, allowed_of[cam_id]
            )
            return score / np.float32(scales[cam_id])

        masks, sdfs, added = fill_from_views(
            masks, sdfs, filled, params.volume, params.hull, params.fill, evidence
        )
    # after a fill the tolerant hull lacks what most views miss, and a garment of the
    # backdrop's hue is shadow-like: trimming would take back what the fill added
    if params.trim is not None and added == 0:
        kept = [cam for cam in usable if cam.id in masks]
        shadow_params = params.floor_shadow or FloorShadowParams()

        def removable(cam_id: str) -> np.ndarray:
            return shadow_like(images[cam_id], backgrounds[cam_id], scales[cam_id], shadow_params)

        masks, sdfs, _ = trim_to_views(masks, sdfs, kept, params.volume, params.trim, removable)
    # last: the colours of the supporting views must not include what the trim drops (the
    # shadow tips a single view keeps), and the rule's own hull already vouches for what
    # it adds
    views_disagree = False
    if params.informative is not None:
        views_disagree = _add_informative(
            images, backgrounds, usable, params, scales, masks, sdfs, added > 0
        )
    if params.shadow_carving is not None and added > 0 and shadow is not None:
        assert params.floor_shadow is not None
        kept = [cam for cam in usable if cam.id in masks]
        carving = shadow_carved(
            images,
            backgrounds,
            masks,
            kept,
            params.volume,
            scales,
            shadow,
            params.floor_shadow,
            params.shadow_carving,
        )
        for cam_id in masks:
            if carving.masks[cam_id] is not masks[cam_id]:
                masks[cam_id] = carving.masks[cam_id]
                sdfs[cam_id] = signed_distance(masks[cam_id])
    outline = params.outline
    if outline is not None and added == 0 and (views_disagree or not outline.only_disagreeing):
        anchors: dict[str, np.ndarray] = {}
        if outline.anchor is not None:
            kept = [cam for cam in usable if cam.id in masks]
            anchors = vouched_pixels(masks, kept, params.volume, outline.anchor)
        for cam_id in masks:
            refined = refined_outline(
                images[cam_id],
                backgrounds[cam_id],
                masks[cam_id],
                outline,
                scales[cam_id],
                anchors.get(cam_id),
            )
            if (refined != masks[cam_id]).any():
                masks[cam_id] = refined
                sdfs[cam_id] = signed_distance(refined)
    boundary = params.boundary
    if (
        boundary is not None
        and added == 0
        and (views_disagree or not boundary.only_disagreeing)
        and large_enough(masks, boundary)
    ):
        for cam_id in masks:
            factor = scales[cam_id] ** params.silhouette.noise_exponent
            decided = decided_outline(
                images[cam_id], backgrounds[cam_id], masks[cam_id], boundary, factor
            )
            if (decided != masks[cam_id]).any():
                masks[cam_id] = decided
                sdfs[cam_id] = signed_distance(decided)
    return masks, sdfs


def windowed_silhouettes(
    images: Mapping[str, np.ndarray],
    backgrounds: Mapping[str, np.ndarray],
    cameras: Sequence[CameraCalib],
    params: ReconstructionParams,
    dropped: dict[str, str],
) -> dict[str, WindowSilhouette]:
    """:func:`silhouettes_of` coarse to fine (``params.coarse_to_fine``, no fill): the same
    checks of every image, the same decision, full resolution only around the person.

    returns : camera id -> :class:`WindowSilhouette` of the usable views
    dropped : filled with camera id -> why its view is not used (``on_bad_view="drop"``)
    """
    assert params.coarse_to_fine is not None
    pyramid = params.coarse_to_fine
    usable = _usable_views(
        images,
        backgrounds,
        cameras,
        params,
        dropped,
        lambda image: sampled_garbled_fraction(image, pyramid.screen_row_step),
    )
    windows = coarse_to_fine_silhouettes(
        images,
        backgrounds,
        usable,
        params.volume,
        params.silhouette,
        params.floor_shadow,
        pyramid,
        params.adapt_noise,
        lambda cam, problem: _drop_or_fail(cam, problem, params, dropped),
        params.threads,
    )
    out: dict[str, WindowSilhouette] = {}
    for cam in usable:
        if cam.id not in windows:
            continue
        fraction = windows[cam.id].area_fraction
        if fraction > params.max_silhouette_fraction:
            _drop_or_fail(
                cam,
                f"camera {cam.id}: {100 * fraction:.0f}% of the image differs from the clean "
                "plate (noise, exposure or a different scene)",
                params,
                dropped,
            )
            continue
        out[cam.id] = windows[cam.id]
    return out


def _redo_on_whole_images(
    images: Mapping[str, np.ndarray],
    backgrounds: Mapping[str, np.ndarray],
    cameras: Sequence[CameraCalib],
    windows: Mapping[str, WindowSilhouette],
    params: ReconstructionParams,
) -> bool:
    """Whether the windows' views disagree, so that the frame's silhouettes are made again
    on the whole images with every appearance step (``fast_appearance.py``)."""
    assert params.coarse_to_fine is not None
    if not params.coarse_to_fine.redo_where_views_disagree:
        return False
    return views_disagree(
        images,
        backgrounds,
        cameras,
        windows,
        params.volume,
        params.informative,
        params.silhouette.noise_exponent,
        params.coarse_to_fine.redo_min_median_band,
        params.coarse_to_fine.redo_band_width_px,
    )


def _full_distances(views: Sequence[SilhouetteView]) -> dict[str, np.ndarray]:
    """Camera id -> (H, W) signed distance of each view (windows put back on the image)."""
    out = {}
    for view in views:
        sdf = view.signed_distance
        if view.offset != (0, 0) or sdf.shape != view.camera.shape:
            full = np.zeros(view.camera.shape, dtype=bool)
            col, row = view.offset
            full[row : row + sdf.shape[0], col : col + sdf.shape[1]] = sdf > 0
            sdf = signed_distance(full)
        out[view.camera.id] = sdf
    return out


def _second_pass(
    images: Mapping[str, np.ndarray],
    backgrounds: Mapping[str, np.ndarray],
    cameras: Sequence[CameraCalib],
    params: ReconstructionParams,
    scales: Mapping[str, float],
    masks: dict[str, np.ndarray],
    sdfs: dict[str, np.ndarray],
    allowed_of: dict[str, np.ndarray | None],
) -> None:
    """Segment again, in place, every view where the first pass let a pixel of the body
    (``shadow.body_projections``) be explained as the floor shadow."""
    assert params.floor_shadow is not None
    body = body_projections(
        sdfs, [c for c in cameras if c.id in masks], params.volume, params.floor_shadow
    )
    for cam in cameras:
        allowed = allowed_of.get(cam.id)
        if cam.id not in body or allowed is None:
            continue
        if not (allowed & body[cam.id] & ~masks[cam.id]).any():
            continue
        allowed = allowed & ~body[cam.id]
        allowed_of[cam.id] = allowed
        mask = silhouette(
            images[cam.id], backgrounds[cam.id], params.silhouette.scaled(scales[cam.id]), allowed
        )
        if mask.mean() <= params.max_silhouette_fraction:
            masks[cam.id] = mask
            sdfs[cam.id] = signed_distance(mask)


def _add_informative(
    images: Mapping[str, np.ndarray],
    backgrounds: Mapping[str, np.ndarray],
    cameras: Sequence[CameraCalib],
    params: ReconstructionParams,
    scales: Mapping[str, float],
    masks: dict[str, np.ndarray],
    sdfs: dict[str, np.ndarray],
    filled: bool = False,
) -> bool:
    """Add to every view, in place, what the views that could tell the person from the
    backdrop vouch for (``informative.py``). After a cross-view fill (``filled``) the
    silhouettes hold pixels no image showed, so their colours are not held to one
    surface colour (``visible_match_fraction`` off), and the rule keeps its 2 cm voxels at
    every resolution (``voxel_px`` off: on the finer voxels green-screen/backdrop's filled
    frame came back too thin and its hull collapsed at 1/4; docs/appearance.md, eighth round).

    returns : whether any view gained pixels (the views disagreed)"""
    assert params.informative is not None
    informative = params.informative
    if filled:
        informative = replace(informative, visible_match_fraction=0.0, voxel_px=None)
    kept = [cam for cam in cameras if cam.id in masks]
    gains = TAKE_GAINS(backgrounds, kept, params.volume, informative.floor_step)
    result = informative_silhouettes(
        images,
        masks,
        kept,
        params.volume,
        gains,
        scales,
        informative,
        params.silhouette.noise_exponent,
        params.informative_hull,
    )
    for cam_id in result.added:
        masks[cam_id] = result.masks[cam_id]
        sdfs[cam_id] = signed_distance(masks[cam_id])
    return bool(result.added)


def reconstruct_frame(
    images: Mapping[str, np.ndarray],
    backgrounds: Mapping[str, np.ndarray],
    cameras: Sequence[CameraCalib],
    params: ReconstructionParams | None = None,
) -> FrameMesh:
    """Reconstruct the body of one synchronized frame set.

    images : camera id -> (H, W, 3) RGB or (H, W) mono uint8, the frame (missing views absent)
    backgrounds : camera id -> clean plate of the empty studio, same shape as the image
    cameras : the rig's calibrations (a camera without an image counts as missing)
    returns : :class:`FrameMesh` in world metres
    raises : ReconstructionError (EMPTY_FRAME_SET, CORRUPTED_IMAGE, TOO_FEW_VIEWS,
        NO_PERSON, OUTSIDE_VOLUME, MESHING_FAILED)
    """
    params = params or ReconstructionParams()
    attempts = reconstruction_attempts(params)
    for attempt in attempts[:-1]:
        try:
            return _reconstruct_once(images, backgrounds, cameras, attempt)
        except ReconstructionError as exc:
            if exc.reason is not FailureReason.HULL_COLLAPSED:
                raise
    return _reconstruct_once(images, backgrounds, cameras, attempts[-1])


def reconstruction_attempts(params: ReconstructionParams) -> list[ReconstructionParams]:
    """The parameters :func:`reconstruct_frame` tries in turn while the hull collapses:
    with ``fill_only_on_collapse``, no fill first, then the fill at each of
    ``fill.collapse_fractions``; otherwise ``params`` alone. Each is one reconstruction
    (``fill_only_on_collapse`` off)."""
    if params.fill is None or not params.fill_only_on_collapse:
        return [params]
    fill = params.fill
    once = replace(params, fill_only_on_collapse=False)
    return [replace(once, fill=None)] + [
        replace(once, fill=replace(fill, missed_fraction=f))
        for f in (fill.collapse_fractions or (fill.missed_fraction,))
    ]


def _reconstruct_once(
    images: Mapping[str, np.ndarray],
    backgrounds: Mapping[str, np.ndarray],
    cameras: Sequence[CameraCalib],
    params: ReconstructionParams,
) -> FrameMesh:
    """:func:`reconstruct_frame` with ``params`` as they are (no fill fallback)."""
    start = ThreadUsage.now()
    usage = StageUsage()
    known = [cam for cam in cameras if cam.id in images]
    if not images or not known:
        raise ReconstructionError(
            FailureReason.EMPTY_FRAME_SET,
            "the frame set has no image of any calibrated camera"
            + (f" (images for {sorted(images)[:5]}...)" if images else ""),
        )
    missing = tuple(cam.id for cam in cameras if cam.id not in images)

    t0 = ThreadUsage.now()
    dropped: dict[str, str] = {}
    windows = None
    if params.coarse_to_fine is not None and params.fill is None:
        windows = windowed_silhouettes(images, backgrounds, known, params, dropped)
        if _redo_on_whole_images(images, backgrounds, known, windows, params):
            windows = None
            dropped.clear()
    if windows is not None:
        views = [windows[cam.id].view(cam) for cam in known if cam.id in windows]
        touching = tuple(c for c, w in windows.items() if w.touches_border())
        any_person = any(w.mask.any() for w in windows.values())
    else:
        masks, sdfs = silhouettes_of(images, backgrounds, known, params, dropped)
        views = [SilhouetteView(cam, sdfs[cam.id]) for cam in known if cam.id in masks]
        touching = tuple(c for c, m in masks.items() if _touches_border(m))
        any_person = any(m.any() for m in masks.values())
    used = [view.camera for view in views]
    if not views:
        raise ReconstructionError(
            FailureReason.TOO_FEW_VIEWS, "no usable view: " + "; ".join(dropped.values())
        )
    if not any_person:
        raise ReconstructionError(
            FailureReason.NO_PERSON, "no silhouette in any view: nobody in front of the cameras"
        )
    usage.add("silhouettes", ThreadUsage.now().since(t0))

    t0 = ThreadUsage.now()
    hull = visual_hull(views, params.volume, params.hull, params.threads)
    if params.consistency is not None:
        agreement = check_hull(hull, views, params.volume, params.consistency, params.threads)
        hull.stats["loose_hull_height_m"] = agreement.loose_height
        hull.stats["views_missing_trunk"] = float(len(agreement.views_missing_trunk))
    usage.add("hull", ThreadUsage.now().since(t0))

    t0 = ThreadUsage.now()
    refined: VoxelField = hull
    counts = dict(hull.stats)
    if params.refine is not None:
        colour = colour_views(used, images, _full_distances(views), params.refine.blur_sigma_px)
        carve = space_carve(hull, colour, params.refine)
        refined = carved_field(hull, carve)
        counts.update(carve.stats)
    usage.add("refinement", ThreadUsage.now().since(t0))

    t0 = ThreadUsage.now()
    if params.mesher == "marching":
        vertices, faces, mesh_stats = marching_mesh(refined, params.marching)
    else:
        points, normals = surface_points(refined)
        box = params.unit_box or UnitBox.from_volume(params.volume)
        vertices, faces = poisson_mesh(points, normals, box, params.mesh)
        vertices, faces, mesh_stats = crop_to_support(vertices, faces, points, params.mesh)
        mesh_stats["surface_points"] = float(len(points))
    counts.update(mesh_stats)
    counts.update({"mesh_vertices": float(len(vertices)), "mesh_faces": float(len(faces))})
    usage.add("poisson", ThreadUsage.now().since(t0))
    usage.add("total", ThreadUsage.now().since(start))

    stats = FrameStats(
        views_used=tuple(cam.id for cam in used),
        views_missing=missing,
        views_dropped=dropped,
        views_touching_border=touching,
        counts=counts,
        watertight=is_watertight(faces),
    )
    return FrameMesh(vertices, faces, stats, usage.wall_s, usage.cpu_s, usage.minor_faults)
