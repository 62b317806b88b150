"""Wrong silhouette pixels by class: a shifted outline, or whole parts and blobs, at the
feet or elsewhere (``silhouette_errors.py``, ``bench_appearance.py --rim``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from stc_service.reconstruction.calib import CameraCalib

CLASSES = ("rim-", "feet-", "other-", "rim+", "feet+", "other+")
FEET_HEIGHT_M = 0.15
"""The true mesh's points below this height are the feet (shoes, the floor beside them)."""


@dataclass(frozen=True)
class ViewErrors:
    """One view's wrong pixels by class, as fractions of its true person pixels.

    fractions : (6,) float in ``CLASSES`` order; pixels : (6,) int, the counts
    """

    fractions: np.ndarray
    pixels: np.ndarray


def feet_region(camera: CameraCalib, vertices: np.ndarray) -> np.ndarray:
    """The pixels nearer to the projection of a true mesh point below ``FEET_HEIGHT_M``
    than to one above it: (H, W) bool (the feet, and what lies beside them in the image:
    floor shadows), whatever the camera's roll.

    vertices : (V, 3) float, the true posed mesh, world metres (+z up, feet on z = 0)
    """
    h, w = camera.shape
    uv, _, valid = camera.project(np.asarray(vertices, np.float32))
    col = np.clip(np.rint(uv[:, 0]).astype(np.intp), 0, w - 1)
    row = np.clip(np.rint(uv[:, 1]).astype(np.intp), 0, h - 1)
    low = np.asarray(vertices)[:, 2] < FEET_HEIGHT_M
    out = []
    for part in (low, ~low):
        seeds = np.ones((h, w), dtype=bool)
        seeds[row[valid & part], col[valid & part]] = False
        out.append(ndimage.distance_transform_edt(seeds) if not seeds.all() else np.inf)
    return np.asarray(out[0] < out[1])


def classify(
    mask: np.ndarray, true: np.ndarray, rim_px: float, feet: np.ndarray | None = None
) -> ViewErrors:
    """Split a view's missing and extra pixels into a shifted outline and the rest.

    mask, true : (H, W) bool, the silhouette and the true one
    rim_px : a wrong pixel is *rim* when it lies within this many pixels of the true
        outline and (a missing one) within as many of the silhouette: the outline moved
        by a pixel or two; a missing pixel farther from the silhouette is a part lost
    feet : (H, W) bool, :func:`feet_region` (None: no pixel is the feet)
    """
    area = max(int(true.sum()), 1)
    inside = ndimage.distance_transform_edt(true)  # to the nearest background pixel
    outside = ndimage.distance_transform_edt(~true)  # to the nearest person pixel
    to_mask = ndimage.distance_transform_edt(~mask) if mask.any() else np.full(mask.shape, np.inf)
    feet = np.zeros_like(true) if feet is None else feet
    missing = true & ~mask
    extra = mask & ~true
    counts = []
    for wrong, rim in (
        (missing, (inside <= rim_px) & (to_mask <= rim_px)),
        (extra, outside <= rim_px),
    ):
        away = wrong & ~rim
        counts += [int((wrong & rim).sum()), int((away & feet).sum()), int((away & ~feet).sum())]
    pixels = np.array(counts)
    return ViewErrors(pixels / area, pixels)
