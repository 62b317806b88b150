"""Wrong silhouette pixels by class: on the true outline's rim or away from it, at the
feet or elsewhere (``silhouette_errors.py``, ``bench_appearance.py --rim``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

CLASSES = ("rim-", "feet-", "other-", "rim+", "feet+", "other+")


@dataclass(frozen=True)
class ViewErrors:
    """One view's wrong pixels by class, as fractions of its true person pixels.

    fractions : (6,) float in ``CLASSES`` order; pixels : (6,) int, the counts
    """

    fractions: np.ndarray
    pixels: np.ndarray


def classify(mask: np.ndarray, true: np.ndarray, rim_px: float) -> ViewErrors:
    """Split a view's missing and extra pixels by their distance to the true outline.

    mask, true : (H, W) bool, the silhouette and the true one
    rim_px : a wrong pixel whose centre is within this many pixels of the other side of
        the true outline counts as rim
    """
    area = max(int(true.sum()), 1)
    inside = ndimage.distance_transform_edt(true)  # to the nearest background pixel
    outside = ndimage.distance_transform_edt(~true)  # to the nearest person pixel
    rows = np.flatnonzero(true.any(axis=1))
    feet = np.zeros_like(true)
    if len(rows):
        top, bottom = rows[0], rows[-1]
        feet[int(bottom - 0.1 * (bottom - top)) :] = True
    missing = true & ~mask
    extra = mask & ~true
    counts = []
    for wrong, dist in ((missing, inside), (extra, outside)):
        rim = wrong & (dist <= rim_px)
        away = wrong & ~rim
        counts += [int(rim.sum()), int((away & feet).sum()), int((away & ~feet).sum())]
    pixels = np.array(counts)
    return ViewErrors(pixels / area, pixels)
