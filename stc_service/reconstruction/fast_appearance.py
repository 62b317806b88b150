"""When the fast path's windowed silhouettes must be redone on the whole images.

The appearance steps of issue 12 (the trim, the colour-informed step ``informative.py``,
the outline step ``outline.py`` and its ``vouched.py`` anchors) run in
``pipeline.silhouettes_of``, on the whole images. The fast path's windowed silhouettes
(``coarse_to_fine.py``) run the colour model, the floor vote and its second pass only, so
a suit of the backdrop's colour loses the parts each view cannot tell from its wall.

Those steps change a frame only where the views disagree, and the colour-informed step
says so first, cheaply: its band estimate (``informative.median_band_gain``: band pixels
outside each silhouette that look like the person beside them) opens its own gate
(``InformativeParams.min_median_band``). The same estimate is made here on the windows
(each a crop of its image, seen by its window camera); where it opens, the frame's
silhouettes are made again on the whole images, with every step. Where it stays shut
(the default studio: the median view has 0.03-0.06 % such pixels against the 0.1 % gate),
the windowed silhouettes stand as they were, to the pixel.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from stc_service.reconstruction.calib import CameraCalib
from stc_service.reconstruction.coarse_to_fine import (
    WindowSilhouette,
    coarse_camera,
    shrink,
    window_camera,
)
from stc_service.reconstruction.hull import VolumeBox
from stc_service.reconstruction.informative import (
    TAKE_GAINS,
    InformativeParams,
    median_band_gain,
)


def band_factor(image_width: int, band_width_px: int) -> int:
    """The shrink factor that brings an image of ``image_width`` pixels to about
    ``band_width_px`` (1 when it is no wider)."""
    return max(1, round(image_width / band_width_px))


def windowed_band_gain(
    images: Mapping[str, np.ndarray],
    backgrounds: Mapping[str, np.ndarray],
    cameras: Sequence[CameraCalib],
    windows: Mapping[str, WindowSilhouette],
    volume: VolumeBox,
    params: InformativeParams,
    noise_exponent: float = 0.5,
    band_width_px: int = 512,
) -> float:
    """``informative.median_band_gain`` of the windowed silhouettes, each window shrunk
    (area average) as its image would be to about ``band_width_px`` columns.

    The estimate counts, as a fraction of a view's pixels, the band pixels that look like
    the person beside them; at full resolution the soft edges (the floor shadow's
    penumbra, the outline's mixed pixels) are many pixels wide and look like their
    neighbours, so the default studio's windows measure 1.0-1.6 % there against 0.04 % at
    512 columns (docs/appearance.md, eighth round, the fast path): the gate is judged at
    the width it was set on.
    images, backgrounds : camera id -> (H, W[, 3]) uint8, the frame and its clean plates
    cameras : the rig's cameras; those with a window are used
    windows : camera id -> :class:`WindowSilhouette` (with its camera's noise scale)
    returns : the median view's fraction (of its own pixels) of band pixels like the
        person beside them; a band that would reach past a window is cut at its edge
        (those pixels lie beyond the coarse silhouette's box and its margin)
    """
    used = [cam for cam in cameras if cam.id in windows]
    gains = TAKE_GAINS(backgrounds, used, volume, params.floor_step)
    crops: dict[str, np.ndarray] = {}
    masks: dict[str, np.ndarray] = {}
    scales: dict[str, float] = {}
    band_cams: list[CameraCalib] = []
    for cam in used:
        found = windows[cam.id]
        crop = np.asarray(images[cam.id])[found.window]
        mask = found.mask
        band_cam = window_camera(cam, found.window)
        factor = band_factor(cam.width, band_width_px)
        if factor > 1 and min(mask.shape) >= factor:
            crop = shrink(crop, factor)
            mask = shrink(mask.astype(np.uint8) * 255, factor) >= 128
            band_cam = coarse_camera(band_cam, mask.shape)
        crops[cam.id] = crop
        masks[cam.id] = mask
        scales[cam.id] = found.noise_scale
        band_cams.append(band_cam)
    return median_band_gain(crops, masks, band_cams, gains, scales, volume, params, noise_exponent)


def views_disagree(
    images: Mapping[str, np.ndarray],
    backgrounds: Mapping[str, np.ndarray],
    cameras: Sequence[CameraCalib],
    windows: Mapping[str, WindowSilhouette],
    volume: VolumeBox,
    params: InformativeParams | None,
    noise_exponent: float = 0.5,
    min_median_band: float | None = None,
    band_width_px: int = 512,
) -> bool:
    """Whether the colour-informed step's band gate opens on the windowed silhouettes
    (False when the step is off or too few views have a window: it would not run).

    min_median_band : the gate's threshold; None = ``params.min_median_band``
    """
    if params is None or sum(cam.id in windows for cam in cameras) < params.min_views:
        return False
    band = windowed_band_gain(
        images,
        backgrounds,
        cameras,
        windows,
        volume,
        params,
        noise_exponent,
        band_width_px,
    )
    threshold = params.min_median_band if min_median_band is None else min_median_band
    return band >= threshold
