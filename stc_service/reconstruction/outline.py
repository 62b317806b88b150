"""Outline pixels: the person's colour just outside a silhouette, the plate's just inside.

At 1/8 scale a person is about 23 px tall on the sim rig, and the silhouettes' remaining
missing pixels lie on the outline (measured on the sweep's first-attempt silhouettes: 65-96 %
within 1 px of the true outline, 95-100 % within 2 px; 0-5 % in holes the silhouette
encloses; docs/appearance.md, seventh round). A pixel next to the silhouette whose colour is
much closer to one of its neighbours inside the silhouette than to its own clean plate is
the person's. A pixel on the silhouette's own rim that matches its plate while every
neighbour deeper inside looks different is the backdrop (the slack the hull-vouched steps
add next to a limb). Both decisions are local to one image (no gains, no other views); a
rim pixel with no neighbour deeper inside (a limb one or two pixels wide) is left alone.

Pure functions on arrays, no I/O.
"""

from __future__ import annotations

import numpy as np
import pydantic.dataclasses
from pydantic import PositiveFloat
from scipy import ndimage

from stc_service.reconstruction.vouched import VouchedParams

_NEIGHBOURS: tuple[tuple[int, int], ...] = tuple(
    (dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1) if (dy, dx) != (0, 0)
)


@pydantic.dataclasses.dataclass(frozen=True)
class OutlineParams:
    """Adding outline pixels.

    min_plate_distance : the pixel's colour must differ from its plate by more than this
        (grey levels, RGB distance, at the reference noise; scaled like the silhouette's
        thresholds): below it the pixel says nothing
    max_ratio : ... and be closer than this times that difference to the colour of one of
        its 8 neighbours inside the silhouette. 20 and 0.3 were read off cases 8, 9, 11
        (docs/appearance.md, seventh round)
    max_rim_plate_distance : a rim pixel closer than this to its plate (grey levels,
        scaled likewise; 0 = keep the rim, the default) ...
    min_interior_ratio : ... and farther than this times that distance from every
        neighbour deeper inside the silhouette is removed. 8 and 1.5 were read off cases 8,
        9, 11: the median view's extra pixels fall by a third to a half, but the rim pixels
        of thin parts it takes in several views cut them from the hull (dark/two-piece
        2.21 -> 11.56 cm), so off
    only_disagreeing : run only on the frames where ``informative.py`` changed a view (the
        views disagreed); where they agree (the default studio) the silhouettes are kept
        to the pixel
    anchor : the neighbour inside must be a pixel the other views vouch for
        (``vouched.py``): a patch of the backdrop one view holds does not grow into more
        of it (textured backdrop's worst view 16.8 -> 9.7 %); None = any silhouette pixel
        (the seventh round)
    """

    min_plate_distance: PositiveFloat = 20.0
    max_ratio: PositiveFloat = 0.3
    max_rim_plate_distance: float = 0.0
    min_interior_ratio: PositiveFloat = 1.5
    only_disagreeing: bool = True
    anchor: VouchedParams | None = VouchedParams()


def _shifted(array: np.ndarray, dy: int, dx: int, fill: float | bool) -> np.ndarray:
    """``array`` moved so that ``out[y, x] = array[y + dy, x + dx]`` (``fill`` off the edge)."""
    out = np.full_like(array, fill)
    height, width = array.shape[:2]
    src_y = slice(max(dy, 0), height + min(dy, 0))
    dst_y = slice(max(-dy, 0), height + min(-dy, 0))
    src_x = slice(max(dx, 0), width + min(dx, 0))
    dst_x = slice(max(-dx, 0), width + min(-dx, 0))
    out[dst_y, dst_x] = array[src_y, src_x]
    return out


def _nearest_colour(colour: np.ndarray, among: np.ndarray) -> np.ndarray:
    """(H, W) distance of each pixel's colour to its nearest 8-neighbour in ``among``
    (inf where it has none). colour : (H, W, 3) float32, among : (H, W) bool"""
    nearest = np.full(among.shape, np.inf, dtype=np.float32)
    for dy, dx in _NEIGHBOURS:
        held = _shifted(among, dy, dx, False)
        distance = np.linalg.norm(colour - _shifted(colour, dy, dx, 0.0), axis=2)
        nearest = np.where(held, np.minimum(nearest, distance), nearest)
    return nearest


def refined_outline(
    image: np.ndarray,
    plate: np.ndarray,
    mask: np.ndarray,
    params: OutlineParams,
    noise_scale: float = 1.0,
    anchor: np.ndarray | None = None,
) -> np.ndarray:
    """``mask`` without its plate-like rim pixels, then with its outline pixels.

    image, plate : (H, W, 3) uint8
    mask : (H, W) bool, the silhouette
    noise_scale : the camera's noise relative to the reference (``silhouette.noise_scale``)
    anchor : (H, W) bool, the silhouette pixels an added pixel may be next to (None: all)
    returns : (H, W) bool, the refined silhouette
    """
    rows, cols = np.nonzero(mask)
    if rows.size == 0:
        return mask.copy()
    # every pixel either decision can touch lies within a pixel of the silhouette; two
    # keep the crop's edge (and the erosion's border) away from it: the same result
    window = (
        slice(max(int(rows.min()) - 2, 0), int(rows.max()) + 3),
        slice(max(int(cols.min()) - 2, 0), int(cols.max()) + 3),
    )
    out = np.zeros_like(mask)
    cut = None if anchor is None else anchor[window]
    out[window] = _refined(image[window], plate[window], mask[window], params, noise_scale, cut)
    return out


def _refined(
    image: np.ndarray,
    plate: np.ndarray,
    mask: np.ndarray,
    params: OutlineParams,
    noise_scale: float,
    anchor: np.ndarray | None = None,
) -> np.ndarray:
    """:func:`refined_outline` on a crop around the silhouette (same shapes)."""
    kept = mask
    if params.max_rim_plate_distance > 0:
        colour = image.astype(np.float32)
        plate_distance = np.linalg.norm(colour - plate.astype(np.float32), axis=2)
        interior = ndimage.binary_erosion(mask)
        rim = mask & ~interior
        to_interior = _nearest_colour(colour, interior)
        backdrop = (
            rim
            & np.isfinite(to_interior)
            & (plate_distance < params.max_rim_plate_distance * noise_scale)
            & (to_interior > params.min_interior_ratio * np.maximum(plate_distance, 1.0))
        )
        kept = mask & ~backdrop
    return kept | outline_pixels(image, plate, kept, params, noise_scale, anchor)


def outline_pixels(
    image: np.ndarray,
    plate: np.ndarray,
    mask: np.ndarray,
    params: OutlineParams,
    noise_scale: float = 1.0,
    anchor: np.ndarray | None = None,
) -> np.ndarray:
    """The pixels next to ``mask`` that look like the person beside them.

    image, plate : (H, W, 3) uint8
    mask : (H, W) bool, the silhouette
    noise_scale : the camera's noise relative to the reference (``silhouette.noise_scale``)
    anchor : (H, W) bool, the silhouette pixels a neighbour inside must be among (None: all)
    returns : (H, W) bool, outside ``mask``, to add to it
    """
    colour = image.astype(np.float32)
    plate_distance = np.linalg.norm(colour - plate.astype(np.float32), axis=2)
    person_distance = _nearest_colour(colour, mask if anchor is None else mask & anchor)
    return (
        ~mask
        & (plate_distance > params.min_plate_distance * noise_scale)
        & (person_distance < params.max_ratio * plate_distance)
    )
