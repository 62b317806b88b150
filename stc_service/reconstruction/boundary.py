"""The outline decided pixel by pixel: the plate's colour or the person's beside it.

Most of the sweep's wrong silhouette pixels lie on the outline: at 1/4 scale 79-90 % of
them are extra pixels within 2 px of the true outline on the grey and textured studios
(the colour-informed step's hull projects about a voxel wider than the person;
``benchmarks/silhouette_errors.py``, docs/appearance-silhouettes.md). The renderer samples
each pixel at its centre, so a rim pixel shows either the plate or the person, and its
colour says which: a silhouette pixel within ``band_px`` of the outline whose colour is
much closer to its own clean plate than to every colour of the person nearby (the
silhouette pixels within ``radius_px`` that no plate explains, or deeper inside than
``core_px``) is the backdrop: alpha
well under one half on the line from the plate's colour to the person's. Where the person
nearby looks like the plate (a suit of the backdrop's colour) the colours say nothing and
the pixel is left as it is; so is a pixel with no such person pixel within ``radius_px``
(a limb of the backdrop's colour: the rim rule of ``outline.py``, which compared a rim
pixel with its neighbours deeper inside, cut those from the hull; docs/appearance.md,
seventh round). Optionally (``add``, off) a pixel just outside that is much closer to the
person's colour nearby than to its plate is added.

Pure functions on arrays, no I/O.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Annotated

import numpy as np
import pydantic.dataclasses
from pydantic import Field, PositiveFloat, PositiveInt
from scipy import ndimage


@pydantic.dataclasses.dataclass(frozen=True)
class BoundaryParams:
    """The rim decision.

    band_px : pixels within this distance of the outline are decided (both sides)
    radius_px : the person's colours are those of the silhouette pixels within this
        distance of the decided pixel that differ from their plate by more than
        ``min_contrast`` (pixels no plate explains) ...
    core_px : ... or lie deeper than this inside the silhouette (0: none): a suit of the
        backdrop's colour has the plate's colour inside too, and its own rim is kept.
        Without them, grey/backdrop/broad lost a part of its suit's rim in every view at
        1/4 (missing 0.48 -> 0.98 %, mesh 1.22 -> 2.24 cm); with 3 it loses 0.62 % (and
        grey/mottled keeps a little more slack: 1.15 against 0.83 % extra)
    ratio : a silhouette pixel is the backdrop when its distance to its plate is under
        ``ratio`` times its distance to the nearest of those colours (and a pixel outside
        is the person when its distance to them is under ``ratio`` times its distance to
        the plate). 0.3 (alpha about 1/4 on the line between the two colours: a
        motion-blurred pixel half the person's stays) was chosen on grey/mottled at 1/4
        against 0.5 (more of the person's own rim taken: 0.33 % missing against 0.17 %)
        and 0.2 (less slack taken), with ``radius_px`` 3 against 2 (a tie), 4 and 5;
        ``core_px`` on grey/backdrop/broad; the other twelve cases score it
        (docs/appearance-silhouettes.md)
    min_contrast : that nearest person colour must differ from its own plate by more than
        this (grey levels, RGB distance, at the reference noise; scaled like the silhouette
        thresholds): below it the person there looks like the backdrop, and the colours
        cannot tell the two apart
    add : also add the pixels outside that look like the person (False: only remove)
    only_disagreeing : run only on the frames where ``informative.py`` changed a view;
        where the views agree (the default studio) the silhouettes are kept to the pixel
    min_median_area_px : run only where the median view's silhouette has at least this many
        pixels (:func:`large_enough`): on the sim rig the person is 2100-2800 px a view at
        1/4 and 500-700 at 1/8, where a 2 px band is most of a limb; at 1/8 the step cost
        grey/backdrop/broad's fast-path mesh 0.96 -> 2.73 cm
        (tests/test_reconstruction_fast_appearance.py), so it is off there
    """

    band_px: PositiveInt = 2
    radius_px: PositiveInt = 3
    core_px: int = 3
    ratio: Annotated[float, Field(gt=0, lt=1)] = 0.3
    min_contrast: PositiveFloat = 20.0
    add: bool = False
    only_disagreeing: bool = True
    min_median_area_px: int = 1200


def large_enough(masks: Mapping[str, np.ndarray], params: BoundaryParams) -> bool:
    """Whether the median view's silhouette (camera id -> (H, W) bool) is large enough for
    the step (``min_median_area_px``)."""
    if not masks:
        return False
    areas = [int(np.count_nonzero(mask)) for mask in masks.values()]
    return float(np.median(areas)) >= params.min_median_area_px


def _disk(radius: int) -> list[tuple[int, int]]:
    return [
        (dy, dx)
        for dy in range(-radius, radius + 1)
        for dx in range(-radius, radius + 1)
        if dy * dy + dx * dx <= radius * radius
    ]


def decided_outline(
    image: np.ndarray,
    plate: np.ndarray,
    mask: np.ndarray,
    params: BoundaryParams,
    noise_scale: float = 1.0,
) -> np.ndarray:
    """``mask`` with its outline pixels decided by their colour (module doc).

    image, plate : (H, W, 3) uint8
    mask : (H, W) bool, the silhouette
    noise_scale : the camera's noise relative to the reference, already raised to the
        silhouette's ``noise_exponent`` (the factor its thresholds are scaled by)
    returns : (H, W) bool
    """
    rows, cols = np.nonzero(mask)
    if rows.size == 0:
        return mask.copy()
    pad = params.band_px + params.radius_px + 2
    window = (
        slice(max(int(rows.min()) - pad, 0), int(rows.max()) + pad + 1),
        slice(max(int(cols.min()) - pad, 0), int(cols.max()) + pad + 1),
    )
    out = mask.copy()
    out[window] = _decided(image[window], plate[window], mask[window], params, noise_scale)
    return out


def _decided(
    image: np.ndarray,
    plate: np.ndarray,
    mask: np.ndarray,
    params: BoundaryParams,
    noise_scale: float,
) -> np.ndarray:
    """:func:`decided_outline` on a crop around the silhouette (same shapes)."""
    inside = ndimage.distance_transform_edt(mask)
    outside = ndimage.distance_transform_edt(~mask)
    rim = mask & (inside <= params.band_px)
    beside = ~mask & (outside <= params.band_px) if params.add else np.zeros_like(mask)
    decided = rim | beside
    colour = image.astype(np.float32)
    plate_distance = np.linalg.norm(colour - plate.astype(np.float32), axis=2)
    core = mask & (plate_distance > params.min_contrast * noise_scale)
    if params.core_px > 0:
        core |= mask & (inside > params.core_px)
    if not decided.any() or not core.any():
        return mask
    at = np.nonzero(decided)
    height, width = mask.shape
    here = colour[at]
    person = np.full(len(at[0]), np.inf, dtype=np.float32)
    contrast = np.zeros(len(at[0]), dtype=np.float32)
    for dy, dx in _disk(params.radius_px):
        y, x = at[0] + dy, at[1] + dx
        valid = (y >= 0) & (y < height) & (x >= 0) & (x < width)
        y, x = np.clip(y, 0, height - 1), np.clip(x, 0, width - 1)
        held = valid & core[y, x]
        neighbour = colour[y, x]
        distance = np.linalg.norm(here - neighbour, axis=1)
        closer = held & (distance < person)
        person = np.where(closer, distance, person)
        # how unlike its own plate the person colour that explains the pixel best is: a
        # colour of the suit that the plate explains says nothing
        contrast = np.where(closer, plate_distance[y, x], contrast)
    plate_d = plate_distance[at]
    known = np.isfinite(person) & (contrast > params.min_contrast * noise_scale)
    out = mask.copy()
    backdrop = known & rim[at] & (plate_d < params.ratio * person)
    out[at[0][backdrop], at[1][backdrop]] = False
    if params.add:
        body = known & beside[at] & (person < params.ratio * plate_d)
        out[at[0][body], at[1][body]] = True
    return out
