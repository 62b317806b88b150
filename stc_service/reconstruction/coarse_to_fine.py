"""Silhouettes coarse to fine: the whole image at a coarse level, full resolution only
around the person.

At 2048x1088 the person covers a few per cent of a view, yet every full-image operation
(the floor-shadow vote's blurs, the shadow mask's colour model, the broken-transfer check,
the signed distance) costs as much as the whole silhouette. So each view is handled on an
image pyramid of two levels:

* the *coarse* level (the image and plate shrunk by ``coarse_factor``, area-averaged) runs
  the floor-shadow vote (a floor grid in world metres: it needs no full resolution) and
  the silhouette decision of ``silhouette.py`` unchanged, which says where the person is;
* the *fine* level runs the same decision (``silhouette.silhouette`` and
  ``shadow.shadow_allowed``, with the full-resolution noise scale) only on a window of the
  full image: the coarse silhouette's box grown by ``window_margin_px``. Its signed distance
  is computed on that window (``hull.SilhouetteView.offset``); the hull reads a point
  outside the window as outside, at least its distance to the window.

The noise scale is measured at full resolution on a sparse sample of pixels and the
broken-transfer check (``pipeline.garbled_fraction``) on every ``screen_row_step``-th
pair of rows: both are fractions over the image, which a regular sample estimates well.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Annotated

import cv2
import numpy as np
import pydantic.dataclasses
from pydantic import Field, NonNegativeInt, PositiveInt

from stc_service.reconstruction.calib import CameraCalib
from stc_service.reconstruction.hull import SilhouetteView, VolumeBox
from stc_service.reconstruction.parallel import map_ordered
from stc_service.reconstruction.plates import derived_once
from stc_service.reconstruction.shadow import (
    FloorShadow,
    FloorShadowParams,
    body_hull,
    body_in_view,
    floor_shadow,
    shadow_allowed,
    shadow_cells_in_view,
)
from stc_service.reconstruction.silhouette import (
    SilhouetteError,
    SilhouetteParams,
    noise_scale,
    signed_distance,
    silhouette,
)

Window = tuple[slice, slice]


@pydantic.dataclasses.dataclass(frozen=True)
class CoarseToFineParams:
    """The two-level silhouette path.

    coarse_factor : the coarse level is the image shrunk by this factor (area average), >= 2
    window_margin_px : full-resolution pixels added around the coarse silhouette's box
        (a coarse pixel misses at most a few fine ones; a thin finger the coarse level
        does not see still lies within a hand's reach of the box)
    noise_step : sub-sampling of rows and columns when measuring the noise at full resolution
    screen_row_step : the broken-transfer check looks at every n-th pair of rows
    redo_where_views_disagree : where the colour-informed step's band gate opens on the
        windows (``fast_appearance.views_disagree``), the frame's silhouettes are made
        again on the whole images with every appearance step (docs/appearance.md, eighth
        round, the fast path);
        False = the windows stand whatever the views say
    redo_min_median_band : that gate's threshold on the windows (the median view's
        fraction of band pixels like the person beside them); None = the step's own
        ``InformativeParams.min_median_band``
    redo_band_width_px : that gate is judged on the windows shrunk as their image would be
        to about this many columns (``fast_appearance.windowed_band_gain``)
    """

    coarse_factor: Annotated[int, Field(ge=2)] = 4
    window_margin_px: NonNegativeInt = 32
    noise_step: PositiveInt = 12
    screen_row_step: PositiveInt = 8
    redo_where_views_disagree: bool = True
    redo_min_median_band: Annotated[float, Field(ge=0, lt=1)] | None = None
    redo_band_width_px: Annotated[int, Field(ge=16)] = 512


@dataclass(frozen=True)
class WindowSilhouette:
    """One view's silhouette on its window of the full image.

    mask : (h, w) bool, the silhouette inside the window (outside it nothing is foreground)
    signed_distance : (h, w) float32, pixels, > 0 inside (``silhouette.signed_distance``)
    window : (rows, cols) slices of the full image
    image_shape : (H, W) of the full image
    noise_scale : the camera's noise factor at full resolution (``silhouette.noise_scale``,
        1 without ``adapt_noise``)
    """

    mask: np.ndarray
    signed_distance: np.ndarray
    window: Window
    image_shape: tuple[int, int]
    noise_scale: float = 1.0

    @property
    def offset(self) -> tuple[int, int]:
        """(column, row) of the window's first pixel."""
        return (int(self.window[1].start), int(self.window[0].start))

    @property
    def area_fraction(self) -> float:
        """Fraction of the full image the silhouette covers."""
        return float(self.mask.sum()) / float(self.image_shape[0] * self.image_shape[1])

    def touches_border(self) -> bool:
        """The silhouette reaches the full image's border."""
        rows, cols = self.window
        h, w = self.image_shape
        m = self.mask
        return bool(
            (rows.start == 0 and m[0].any())
            or (rows.stop == h and m[-1].any())
            or (cols.start == 0 and m[:, 0].any())
            or (cols.stop == w and m[:, -1].any())
        )

    def full_mask(self) -> np.ndarray:
        """(H, W) bool, the silhouette on the whole image."""
        out = np.zeros(self.image_shape, dtype=bool)
        out[self.window] = self.mask
        return out

    def view(self, camera: CameraCalib) -> SilhouetteView:
        return SilhouetteView(camera, self.signed_distance, self.offset)


def shrink(image: np.ndarray, factor: int) -> np.ndarray:
    """(H, W[, 3]) uint8 -> (H // factor, W // factor[, 3]) uint8, area-averaged."""
    h, w = image.shape[:2]
    size = (max(1, w // factor), max(1, h // factor))
    return np.asarray(cv2.resize(image, size, interpolation=cv2.INTER_AREA))


def coarse_camera(cam: CameraCalib, image_shape: tuple[int, int]) -> CameraCalib:
    """``cam`` at the resolution of its shrunk image (``image_shape`` = (h, w))."""
    h, w = image_shape
    coarse = cam.scaled(w / cam.width)
    if coarse.shape != (h, w):
        coarse = CameraCalib(cam.id, coarse.K, cam.dist, cam.R, cam.t, w, h)
    return coarse


def window_camera(cam: CameraCalib, window: Window) -> CameraCalib:
    """The camera that films only ``window`` of ``cam``'s image (principal point moved)."""
    rows, cols = window
    K = cam.K.copy()
    K[0, 2] -= cols.start
    K[1, 2] -= rows.start
    return CameraCalib(
        cam.id, K, cam.dist, cam.R, cam.t, cols.stop - cols.start, rows.stop - rows.start
    )


def sampled_garbled_fraction(image: np.ndarray, row_step: int, step: int = 96) -> float:
    """``pipeline.garbled_fraction`` on every ``row_step``-th pair of rows.

    A pixel is garbled where it jumps by more than ``step`` grey levels to both its right
    and its lower neighbour; returns the fraction of the sampled pixels that do.
    """
    px = np.asarray(image)
    if px.ndim == 2:
        px = px[..., None]
    channels = px.shape[2]
    top = px[0 : px.shape[0] - 1 : row_step]
    below = px[1 : px.shape[0] : row_step][: len(top)]
    top = top[: len(below)]
    n = len(top)
    # rows of (W * C) bytes: the uint8 absolute differences in one OpenCV pass each (the
    # int16 casts and numpy reductions over the channel axis cost ten times as much)
    top_rows = np.ascontiguousarray(top).reshape(n, -1)
    below_rows = np.ascontiguousarray(below).reshape(n, -1)
    right = cv2.absdiff(top_rows[:, channels:], top_rows[:, :-channels]).reshape(n, -1, channels)
    down = cv2.absdiff(below_rows[:, :-channels], top_rows[:, :-channels])
    down = down.reshape(n, -1, channels)
    garbled = (_channel_max(right) > step) & (_channel_max(down) > step)
    return np.count_nonzero(garbled) / garbled.size if garbled.size else 0.0


def _channel_max(pixels: np.ndarray) -> np.ndarray:
    """(h, w, C) -> (h, w), the largest channel (pairwise maxima: no reduction kernel)."""
    out = pixels[..., 0]
    for k in range(1, pixels.shape[2]):
        out = np.maximum(out, pixels[..., k])
    return out


def coarse_window(
    coarse_mask: np.ndarray, factor: int, margin_px: int, image_shape: tuple[int, int]
) -> Window | None:
    """The full-resolution window around a coarse silhouette (None if it is empty)."""
    rows = np.flatnonzero(coarse_mask.any(axis=1))
    cols = np.flatnonzero(coarse_mask.any(axis=0))
    if len(rows) == 0:
        return None
    h, w = image_shape
    top = max(int(rows[0]) * factor - margin_px, 0)
    bottom = min((int(rows[-1]) + 1) * factor + margin_px, h)
    left = max(int(cols[0]) * factor - margin_px, 0)
    right = min((int(cols[-1]) + 1) * factor + margin_px, w)
    return (slice(top, bottom), slice(left, right))


def coarse_to_fine_silhouettes(
    images: Mapping[str, np.ndarray],
    backgrounds: Mapping[str, np.ndarray],
    cameras: Sequence[CameraCalib],
    volume: VolumeBox,
    silhouette_params: SilhouetteParams,
    shadow_params: FloorShadowParams | None,
    params: CoarseToFineParams,
    adapt_noise: bool,
    reject: Callable[[CameraCalib, str], None],
    threads: int = 1,
) -> dict[str, WindowSilhouette]:
    """The silhouettes of ``cameras`` (already screened: right size, plate present).

    images, backgrounds : camera id -> (H, W[, 3]) uint8
    reject : called with a camera and why its view cannot be used (it may raise), in the
        order of ``cameras``
    threads : the views handled on this many threads (``parallel.py``; the same result)
    returns : camera id -> :class:`WindowSilhouette` (an empty silhouette has a 1x1 window)
    """
    f = params.coarse_factor

    def pyramid(cam: CameraCalib) -> tuple[np.ndarray, np.ndarray, float, float]:
        """The coarse image and plate, the fine and the coarse noise scale."""
        image, plate = images[cam.id], backgrounds[cam.id]
        # the plates are the take's: their coarse level is made once (``plates.py``)
        small, small_plate = shrink(image, f), derived_once(plate, f, lambda p: shrink(p, f))
        if not adapt_noise:
            return small, small_plate, 1.0, 1.0
        fine = noise_scale(image, plate, params.noise_step)
        return small, small_plate, fine, noise_scale(small, small_plate)

    levels = dict(zip([c.id for c in cameras], map_ordered(pyramid, cameras, threads), strict=True))
    small = {cam_id: level[0] for cam_id, level in levels.items()}
    small_bg = {cam_id: level[1] for cam_id, level in levels.items()}
    fine_scale = {cam_id: level[2] for cam_id, level in levels.items()}
    coarse_scale = {cam_id: level[3] for cam_id, level in levels.items()}
    small_cam = {c.id: coarse_camera(c, small[c.id].shape[:2]) for c in cameras}
    shadow: FloorShadow | None = None
    if shadow_params is not None and len(cameras) >= shadow_params.min_views:
        shadow = floor_shadow(
            small,
            small_bg,
            [small_cam[c.id] for c in cameras],
            volume,
            coarse_scale,
            shadow_params,
            threads,
        )

    def segment(cam: CameraCalib) -> tuple[WindowSilhouette, np.ndarray | None] | str:
        """The view's silhouette and its shadow mask, or why it cannot be used."""
        shape = images[cam.id].shape[:2]
        try:
            coarse = _decided(
                small[cam.id],
                small_bg[cam.id],
                small_cam[cam.id],
                silhouette_params.scaled(coarse_scale[cam.id]),
                shadow,
                shadow_params,
            )
            window = coarse_window(coarse, f, params.window_margin_px, shape)
            if window is None:
                empty = np.zeros((1, 1), dtype=bool)
                found = WindowSilhouette(
                    empty,
                    signed_distance(empty),
                    (slice(0, 1), slice(0, 1)),
                    shape,
                    fine_scale[cam.id],
                )
                return found, None
            allowed = _allowed(
                images[cam.id][window],
                backgrounds[cam.id][window],
                window_camera(cam, window),
                shadow,
                shadow_params,
            )
            fine = silhouette(
                images[cam.id][window],
                backgrounds[cam.id][window],
                silhouette_params.scaled(fine_scale[cam.id]),
                allowed,
            )
        except SilhouetteError as exc:
            return f"camera {cam.id}: {exc}"
        found = WindowSilhouette(fine, signed_distance(fine), window, shape, fine_scale[cam.id])
        return found, allowed

    out: dict[str, WindowSilhouette] = {}
    fine_allowed: dict[str, np.ndarray | None] = {}
    for cam, got in zip(cameras, map_ordered(segment, cameras, threads), strict=True):
        if isinstance(got, str):
            reject(cam, got)
            continue
        out[cam.id], fine_allowed[cam.id] = got
    if shadow is not None and shadow_params is not None:
        scaled = {c.id: silhouette_params.scaled(fine_scale[c.id]) for c in cameras}
        _second_pass(
            images, backgrounds, cameras, volume, scaled, shadow_params, out, fine_allowed, threads
        )
    return out


def _second_pass(
    images: Mapping[str, np.ndarray],
    backgrounds: Mapping[str, np.ndarray],
    cameras: Sequence[CameraCalib],
    volume: VolumeBox,
    scaled: Mapping[str, SilhouetteParams],
    shadow_params: FloorShadowParams,
    windows: dict[str, WindowSilhouette],
    allowed_of: Mapping[str, np.ndarray | None],
    threads: int = 1,
) -> None:
    """``pipeline._second_pass`` on the windows, in place: a window where the first pass
    let a pixel of the first pass's body (``shadow.body_hull``) be the floor shadow is
    segmented again with the body's pixels no shadow."""
    used = [c for c in cameras if c.id in windows]
    hull = body_hull([windows[c.id].view(c) for c in used], volume, shadow_params, threads)
    if hull is None:
        return

    def again(cam: CameraCalib) -> WindowSilhouette | None:
        """The view segmented again, or None where the first pass stands."""
        allowed, found = allowed_of.get(cam.id), windows[cam.id]
        if allowed is None:
            return None
        # the whole view's projection on the window: a hull point outside the window must
        # not be clipped onto its border
        body = body_in_view(hull, cam, shadow_params, found.window)
        if not (allowed & body & ~found.mask).any():
            return None
        window = found.window
        mask = silhouette(
            images[cam.id][window], backgrounds[cam.id][window], scaled[cam.id], allowed & ~body
        )
        return WindowSilhouette(
            mask, signed_distance(mask), window, found.image_shape, found.noise_scale
        )

    for cam, redone in zip(used, map_ordered(again, used, threads), strict=True):
        if redone is not None:
            windows[cam.id] = redone


def _decided(
    image: np.ndarray,
    plate: np.ndarray,
    cam: CameraCalib,
    params: SilhouetteParams,
    shadow: FloorShadow | None,
    shadow_params: FloorShadowParams | None,
) -> np.ndarray:
    """``silhouette.silhouette`` with the floor shadow's allowed pixels of this image."""
    return silhouette(image, plate, params, _allowed(image, plate, cam, shadow, shadow_params))


def _allowed(
    image: np.ndarray,
    plate: np.ndarray,
    cam: CameraCalib,
    shadow: FloorShadow | None,
    shadow_params: FloorShadowParams | None,
) -> np.ndarray | None:
    """Where this image's darker pixels may be the floor shadow (None: nowhere known)."""
    if shadow is None:
        return None
    return shadow_allowed_near_cells(cam, image, plate, shadow, shadow_params)


def shadow_allowed_near_cells(
    cam: CameraCalib,
    image: np.ndarray,
    plate: np.ndarray,
    shadow: FloorShadow,
    params: FloorShadowParams | None,
) -> np.ndarray | None:
    """``shadow.shadow_allowed``, evaluated only on the box its shadow cells project to.

    Nothing outside that box (grown by the splat radius) can be allowed, so the colour
    model runs on the part of the image where the shadow can be: the same mask.
    """
    seen = shadow_cells_in_view(shadow, cam)
    if seen is None:
        return None
    _, uv, depth = seen
    # the splat radius, and the blur's reach so the colour model sees the same neighbours
    radius = int(np.ceil(float(np.max(shadow.cell * cam.focal / depth)) / 2.0)) + 8
    h, w = cam.shape
    u, v = uv[:, 0], uv[:, 1]
    top, bottom = (
        max(int(np.floor(v.min())) - radius, 0),
        min(int(np.ceil(v.max())) + radius + 1, h),
    )
    left, right = (
        max(int(np.floor(u.min())) - radius, 0),
        min(int(np.ceil(u.max())) + radius + 1, w),
    )
    box = (slice(top, bottom), slice(left, right))
    inner = shadow_allowed(window_camera(cam, box), image[box], plate[box], shadow, params)
    if inner is None:
        return None
    out = np.zeros((h, w), dtype=bool)
    out[box] = inner
    return out
