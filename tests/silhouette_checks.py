"""Silhouettes scored against the simulator's true masks, for the appearance tests."""

from __future__ import annotations

import numpy as np


def median_missing_extra(
    masks: dict[str, np.ndarray], truth: dict[str, np.ndarray]
) -> tuple[float, float]:
    """The median view's missing and extra pixels, as fractions of its true person pixels.

    masks, truth : camera id -> (H, W) bool (every camera of ``truth`` in ``masks``)
    """
    missing = [float((t & ~masks[c]).sum() / t.sum()) for c, t in truth.items()]
    extra = [float((masks[c] & ~t).sum() / t.sum()) for c, t in truth.items()]
    return float(np.median(missing)), float(np.median(extra))
