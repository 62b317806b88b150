"""Silhouettes by background subtraction against a clean plate.

Per pixel, the image colour ``I`` is compared with the clean plate ``B`` (both lightly
blurred, which divides the sensor noise by about three) in a shadow-aware colour model
(Horprasert et al. 1999): the brightness ratio ``a = <I, B> / <B, B>`` and the chroma
distortion ``|I - a B|``. A pixel darker than the plate by a shadow-like ratio
(``shadow_min_ratio <= a <= 1``) is scored by its chroma distortion only, so the person's
soft shadow on the floor is not foreground; any other pixel is scored by the full colour
distance ``|I - B|``. Scores are in 8-bit grey levels.

The mask is the hysteresis of two thresholds on the blurred score (weak pixels are kept
where they connect to strong ones: a limb whose colour is close to the background survives
where part of it stands out). The blur widens every edge by about a pixel and bridges
one-pixel gaps, which is what webs a visual hull (an arm beside the trunk, two thighs), so
each pixel is finally decided on its *unblurred* score; a thin part the blur diluted (a
finger) still counts where its unblurred score is strong. Then small holes are filled and
specks removed; holes larger than ``max_hole_area_px`` are real (an arm on the hip) and
kept. Measured on the simulated 50-camera rig at 512x272: 0.1-0.15 % of the person's
pixels wrong (0.8-1 % with the blurred decision alone).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Annotated

import cv2
import numpy as np
import pydantic.dataclasses
from pydantic import Field, NonNegativeFloat, NonNegativeInt, PositiveFloat


class SilhouetteError(ValueError):
    """An image or clean plate that cannot be compared (size, type, values)."""


@pydantic.dataclasses.dataclass(frozen=True)
class SilhouetteParams:
    """Thresholds of background subtraction; grey levels are 8-bit units.

    blur_sigma_px : Gaussian blur of image and plate before comparing, pixels, >= 0
    low_threshold : weak foreground score (kept where connected to strong pixels), > 0
    high_threshold : strong foreground score, >= low_threshold
    shadow_min_ratio : darkest brightness ratio still explained as a shadow, in (0, 1];
        1 switches the shadow model off (mono cameras: without chroma a shadow and a
        darker garment look the same)
    sharp_threshold : unblurred score every foreground pixel needs (the blur widens edges
        and bridges one-pixel gaps); sensor noise alone stays below it
    sharp_strong_threshold : unblurred score that makes a pixel weak foreground even where
        the blur dilutes it (a finger one pixel wide)
    close_radius_px : radius of the morphological closing, pixels, >= 0
    max_hole_area_px : holes up to this area are filled (the person is solid there)
    min_area_fraction : connected parts smaller than this fraction of the largest are removed
    roi_size_px : the person is first located on the images shrunk to about this size
        (longer side, pixels; 0 = work on the whole image), then segmented at full
        resolution inside that box grown by ``roi_margin_px``
    noise_exponent : ``scaled(f)`` multiplies the thresholds by ``f ** noise_exponent``
        (1 = in proportion to the camera's noise); see ``scaled``
    """

    blur_sigma_px: NonNegativeFloat = 0.8
    low_threshold: PositiveFloat = 9.0
    high_threshold: float = 22.0
    shadow_min_ratio: Annotated[float, Field(gt=0, le=1)] = 0.55
    sharp_threshold: float = 12.0
    sharp_strong_threshold: float = 24.0
    close_radius_px: NonNegativeInt = 0
    max_hole_area_px: NonNegativeInt = 4
    roi_size_px: int = 256
    roi_margin_px: int = 16
    min_area_fraction: Annotated[float, Field(ge=0, lt=1)] = 0.02
    noise_exponent: Annotated[float, Field(ge=0, le=1)] = 0.5

    def __post_init__(self) -> None:
        if self.high_threshold < self.low_threshold:
            raise ValueError(
                f"SilhouetteParams: high_threshold must be >= low_threshold, got "
                f"{self.high_threshold} < {self.low_threshold}"
            )

    def scaled(self, factor: float) -> SilhouetteParams:
        """The thresholds for a camera ``factor`` times noisier than the reference.

        They grow as ``factor ** noise_exponent``, not in proportion: the defaults sit
        4-6 noise sigmas above the reference noise, and the hysteresis and speck removal
        keep isolated noise out, so a camera twice as noisy needs less than twice the
        threshold; in proportion, skin against a shadowed wall (a score of 12-26 grey
        levels) was lost on the noisiest cameras of the hard-light studio (3.4 % of the
        dark suit's person pixels missing against 0.6 % unscaled, docs/appearance.md).
        """
        factor = float(factor) ** self.noise_exponent
        return replace(
            self,
            low_threshold=self.low_threshold * factor,
            high_threshold=self.high_threshold * factor,
            sharp_threshold=self.sharp_threshold * factor,
            sharp_strong_threshold=self.sharp_strong_threshold * factor,
        )


REFERENCE_NOISE = 2.0 * np.sqrt(2.0)
"""Std of (frame - plate) per channel the default thresholds are set for: two independent
draws of 2 grey levels of sensor noise."""
MIN_NOISE_SCALE, MAX_NOISE_SCALE = 0.7, 3.0


def noise_scale(image: np.ndarray, background: np.ndarray, step: int = 3) -> float:
    """How much noisier (frame - clean plate) is than the thresholds assume.

    The person covers a few per cent of a view, so the median absolute difference over the
    whole image is the sensor noise of this camera (both draws), robustly (1.4826 MAD).
    image, background : (H, W[, 3]) uint8; step : sub-sampling of rows and columns
    returns : factor in [MIN_NOISE_SCALE, MAX_NOISE_SCALE] for ``SilhouetteParams.scaled``
    """
    a = np.asarray(image)[::step, ::step].astype(np.float32)
    b = np.asarray(background)[::step, ::step].astype(np.float32)
    if a.shape != b.shape:
        raise SilhouetteError(f"image {a.shape} and clean plate {b.shape} differ in size")
    diff = a - b
    # quantisation alone gives a MAD of 0 for a noiseless camera: add its own spread
    sigma = 1.4826 * float(np.median(np.abs(diff - np.median(diff)))) + 0.3
    return float(np.clip(sigma / REFERENCE_NOISE, MIN_NOISE_SCALE, MAX_NOISE_SCALE))


def as_rgb_float(image: np.ndarray, name: str = "image") -> np.ndarray:
    """uint8 (H, W) mono or (H, W, 3) RGB -> (H, W, 3) float32 grey levels."""
    image = np.asarray(image)
    if image.dtype != np.uint8:
        raise SilhouetteError(f"{name}: expected uint8 pixels, got {image.dtype}")
    if image.ndim == 2:
        image = np.repeat(image[:, :, None], 3, axis=2)
    if image.ndim != 3 or image.shape[2] != 3:
        raise SilhouetteError(f"{name}: expected (H, W) or (H, W, 3), got {image.shape}")
    return image.astype(np.float32)


def channel_dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(..., 3) x (..., 3) -> (...), the sum of the channels' products.

    Written out over the three channels: the same float32 sums as ``np.sum(a * b, -1)``
    and ``np.einsum`` (bit for bit), without a reduction over an axis of three, which
    costs several times as much on a full-resolution image.
    """
    products = a * b  # one contiguous pass; the same products, summed in the same order
    out = products[..., 0] + products[..., 1]
    out += products[..., 2]
    return out


def _blur(image: np.ndarray, sigma: float) -> np.ndarray:
    if sigma <= 0:
        return image
    return cv2.GaussianBlur(image, (0, 0), sigmaX=sigma, sigmaY=sigma)


def foreground_score(
    image: np.ndarray,
    background: np.ndarray,
    params: SilhouetteParams | None = None,
    shadow_allowed: np.ndarray | None = None,
) -> np.ndarray:
    """How unlike the clean plate each pixel is, shadows discounted.

    image, background : (H, W, 3) or (H, W) uint8, same size
    shadow_allowed : (H, W) bool, where a darker pixel may be a shadow (``shadow.py``:
        the floor shadow every view agrees on); None = anywhere (a darker pixel with
        ``shadow_min_ratio <= ratio < 1`` is a shadow wherever it is)
    returns : (H, W) float32, grey levels
    """
    params = params or SilhouetteParams()
    floats = as_rgb_float(image, "image"), as_rgb_float(background, "background")
    return _score_of_floats(*floats, params, shadow_allowed)


def _score_of_floats(
    image: np.ndarray,
    background: np.ndarray,
    params: SilhouetteParams,
    shadow_allowed: np.ndarray | None,
) -> np.ndarray:
    """:func:`foreground_score` of (H, W, 3) float32 grey levels (not written to)."""
    img = _blur(image, params.blur_sigma_px)
    bg = _blur(background, params.blur_sigma_px)
    if img.shape != bg.shape:
        raise SilhouetteError(
            f"image {img.shape[:2]} and clean plate {bg.shape[:2]} differ in size"
        )
    ratio = channel_dot(img, bg) / np.maximum(channel_dot(bg, bg), 1.0)
    diff = img - bg
    score = np.sqrt(channel_dot(diff, diff)).astype(np.float32, copy=False)
    if shadow_allowed is None:
        shadow_like = (ratio >= params.shadow_min_ratio) & (ratio < 1.0)
    else:
        shadow_like = shadow_allowed & (ratio < 1.0)
    # the chroma distortion where a shadow may be: all over, or (a floor shadow's few per
    # cent of the pixels) only there
    if np.count_nonzero(shadow_like) > SPARSE_SHADOW_FRACTION * shadow_like.size:
        chroma_vec = img - ratio[:, :, None] * bg
        return np.where(shadow_like, np.sqrt(channel_dot(chroma_vec, chroma_vec)), score)
    # flat positions and np.take on rows of pixels: several times the 2-D tuple index
    at = np.flatnonzero(shadow_like)
    pixels = img.shape[0] * img.shape[1]
    chroma_vec = np.take(img.reshape(pixels, -1), at, axis=0) - np.take(ratio, at)[:, None] * (
        np.take(bg.reshape(pixels, -1), at, axis=0)
    )
    score.reshape(-1)[at] = np.sqrt(channel_dot(chroma_vec, chroma_vec))
    return score


SPARSE_SHADOW_FRACTION = 0.25
"""Above this fraction of shadow-like pixels the chroma is computed on the whole image."""


def _hysteresis(weak: np.ndarray, strong: np.ndarray) -> np.ndarray:
    """The parts of ``weak`` (H, W) bool that contain a ``strong`` pixel."""
    count, labels = cv2.connectedComponents(weak.astype(np.uint8), connectivity=8)
    if count <= 1:
        return np.zeros(weak.shape, dtype=bool)
    keep = np.zeros(count, dtype=bool)
    # repeated labels: no need to make them unique first; np.take on flat positions is a
    # few times numpy's boolean and fancy indexing of a 2-D image
    keep[np.take(labels, np.flatnonzero(strong & weak))] = True
    keep[0] = False
    return np.take(keep, np.asarray(labels, dtype=np.int32))


def _fill_small_holes(mask: np.ndarray, max_area: int) -> np.ndarray:
    if max_area <= 0:
        return mask
    count, labels, stats, _ = cv2.connectedComponentsWithStats(
        (~mask).astype(np.uint8), connectivity=4
    )
    h, w = mask.shape
    small = stats[:, cv2.CC_STAT_AREA] <= max_area
    # a background part touching the border is outside, never a hole
    x, y = stats[:, cv2.CC_STAT_LEFT], stats[:, cv2.CC_STAT_TOP]
    bw, bh = stats[:, cv2.CC_STAT_WIDTH], stats[:, cv2.CC_STAT_HEIGHT]
    touches = (x == 0) | (y == 0) | (x + bw == w) | (y + bh == h)
    fill = small & ~touches
    fill[0] = False  # label 0 is the foreground itself
    return mask | np.take(fill, np.asarray(labels, dtype=np.int32))


def _drop_specks(mask: np.ndarray, min_fraction: float) -> np.ndarray:
    count, labels, stats, _ = cv2.connectedComponentsWithStats(
        mask.astype(np.uint8), connectivity=8
    )
    if count <= 2:
        return mask
    areas = stats[1:, cv2.CC_STAT_AREA]
    keep = np.concatenate([[False], areas >= min_fraction * areas.max()])
    return np.take(keep, np.asarray(labels, dtype=np.int32))


def clean_mask(mask: np.ndarray, params: SilhouetteParams | None = None) -> np.ndarray:
    """Closing, small holes filled, specks removed: (H, W) bool -> (H, W) bool."""
    params = params or SilhouetteParams()
    out = np.asarray(mask, dtype=bool)
    if params.close_radius_px > 0:
        r = params.close_radius_px
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        out = cv2.morphologyEx(out.astype(np.uint8), cv2.MORPH_CLOSE, kernel).astype(bool)
    return _fill_small_holes(out, params.max_hole_area_px)


def person_region(
    image: np.ndarray,
    background: np.ndarray,
    params: SilhouetteParams | None = None,
    shadow_allowed: np.ndarray | None = None,
) -> tuple[slice, slice] | None:
    """Where the person can be: a box found on images shrunk to ``roi_size_px``.

    The person covers a few per cent of a full-resolution view, so the careful per-pixel
    work runs only inside this box (grown by ``roi_margin_px``).
    returns : (rows, cols) slices, or None when nothing differs from the plate
    """
    params = params or SilhouetteParams()
    h, w = image.shape[:2]
    factor = int(round(max(h, w) / params.roi_size_px)) if params.roi_size_px > 0 else 1
    if factor <= 1:
        return (slice(0, h), slice(0, w))
    size = (max(1, w // factor), max(1, h // factor))
    small = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    small_bg = cv2.resize(background, size, interpolation=cv2.INTER_AREA)
    small_allowed = None
    if shadow_allowed is not None:
        small_allowed = cv2.resize(
            shadow_allowed.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST
        ).astype(bool)
    # area averaging already divided the noise by the factor: no blur needed
    score = foreground_score(small, small_bg, replace(params, blur_sigma_px=0.0), small_allowed)
    found = _hysteresis(score > 0.5 * params.low_threshold, score > params.high_threshold)
    found = _drop_specks(found, params.min_area_fraction)
    if not found.any():
        return None
    rows, cols = np.nonzero(found)
    margin = params.roi_margin_px + factor
    sx, sy = w / size[0], h / size[1]
    top, bottom = int(rows.min() * sy) - margin, int((rows.max() + 1) * sy) + margin
    left, right = int(cols.min() * sx) - margin, int((cols.max() + 1) * sx) + margin
    return (slice(max(top, 0), min(bottom, h)), slice(max(left, 0), min(right, w)))


def silhouette(
    image: np.ndarray,
    background: np.ndarray,
    params: SilhouetteParams | None = None,
    shadow_allowed: np.ndarray | None = None,
) -> np.ndarray:
    """The person's silhouette in one view.

    image : (H, W, 3) or (H, W) uint8, the frame
    background : same shape, the clean plate of the empty studio
    shadow_allowed : (H, W) bool, where a darker pixel may be a shadow (see
        ``foreground_score``); None = the colour model alone decides
    returns : (H, W) bool, True on the person
    """
    params = params or SilhouetteParams()
    image, background = np.asarray(image), np.asarray(background)
    if image.shape != background.shape:
        raise SilhouetteError(
            f"image {image.shape} and clean plate {background.shape} differ in size"
        )
    if shadow_allowed is not None and shadow_allowed.shape != image.shape[:2]:
        raise SilhouetteError(
            f"shadow mask {shadow_allowed.shape} and image {image.shape[:2]} differ in size"
        )
    full = np.zeros(image.shape[:2], dtype=bool)
    region = person_region(image, background, params, shadow_allowed)
    if region is None:
        return full
    image, background = image[region], background[region]
    allowed = None if shadow_allowed is None else shadow_allowed[region]
    floats = as_rgb_float(image, "image"), as_rgb_float(background, "background")
    smooth = _score_of_floats(*floats, params, allowed)
    sharp = _score_of_floats(*floats, replace(params, blur_sigma_px=0.0), allowed)
    # a finger one pixel wide is diluted by the blur: it counts where it stands out sharply
    weak = (smooth > params.low_threshold) | (sharp > params.sharp_strong_threshold)
    mask = _hysteresis(weak, smooth > params.high_threshold)
    # the blur spreads an edge a pixel outwards and bridges a one-pixel gap (an arm beside
    # the trunk), so every pixel is finally decided on its unblurred score
    mask &= sharp >= params.sharp_threshold
    full[region] = _drop_specks(clean_mask(mask, params), params.min_area_fraction)
    return full


def signed_distance(mask: np.ndarray, band_px: int = 64) -> np.ndarray:
    """Signed distance to the silhouette outline, pixels (> 0 inside): (H, W) float32.

    The outline runs half-way between a foreground and a background pixel centre, so a
    foreground pixel next to the background is at +0.5 and its neighbour at -0.5. The
    distance is exact within ``band_px`` of the silhouette's bounding box; farther out it
    is the distance to that box, never more than the true distance (the hull's
    coarse-to-fine descent then subdivides a little more, never wrongly).
    """
    inside = np.asarray(mask, dtype=np.uint8)
    if not inside.any():
        return np.full(inside.shape, -1e6, dtype=np.float32)
    if inside.all():
        return np.full(inside.shape, 1e6, dtype=np.float32)
    h, w = inside.shape
    rows, cols = np.nonzero(inside.any(axis=1))[0], np.nonzero(inside.any(axis=0))[0]
    r0, r1, c0, c1 = rows[0], rows[-1], cols[0], cols[-1]
    box = (
        slice(max(r0 - band_px, 0), min(r1 + band_px + 1, h)),
        slice(max(c0 - band_px, 0), min(c1 + band_px + 1, w)),
    )
    dy = np.maximum(np.maximum(r0 - np.arange(h), np.arange(h) - r1), 0).astype(np.float32)
    dx = np.maximum(np.maximum(c0 - np.arange(w), np.arange(w) - c1), 0).astype(np.float32)
    out = 0.5 - np.sqrt(dy[:, None] ** 2 + dx[None, :] ** 2)
    crop = inside[box]
    d_in = cv2.distanceTransform(crop, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    d_out = cv2.distanceTransform(1 - crop, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    if crop.all():  # the silhouette fills its box and the box the image: no background
        d_out = np.zeros_like(d_in)
    out[box] = np.where(crop > 0, d_in - 0.5, 0.5 - d_out)
    return out.astype(np.float32)
