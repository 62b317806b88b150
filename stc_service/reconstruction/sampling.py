"""Sampling images at sub-pixel positions (bilinear, OpenCV pixel convention)."""

from __future__ import annotations

import numpy as np


def bilinear(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear samples of an image; positions outside are clamped to the border.

    image : (H, W) or (H, W, C) float
    uv : (N, 2) float, pixel coordinates (u = column, v = row; pixel centres at integers)
    returns : (N,) or (N, C) float32
    """
    return bilinear_columns(image, uv[:, 0], uv[:, 1])


def bilinear_columns(image: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """:func:`bilinear` at columns u (N,) and rows v (N,) given apart."""
    h, w = image.shape[:2]
    u = np.clip(u, 0.0, w - 1.0)
    v = np.clip(v, 0.0, h - 1.0)
    x0 = np.minimum(u.astype(np.intp), w - 2) if w > 1 else np.zeros(len(u), np.intp)
    y0 = np.minimum(v.astype(np.intp), h - 2) if h > 1 else np.zeros(len(v), np.intp)
    # the fraction of a float32 position is exact in float32 (no float64 round trip)
    fx = (u - x0.astype(u.dtype)).astype(np.float32, copy=False)
    fy = (v - y0.astype(v.dtype)).astype(np.float32, copy=False)
    flat = image.reshape(h * w, -1)
    i00 = y0 * w + x0
    dx = 1 if w > 1 else 0
    dy = w if h > 1 else 0
    if flat.shape[1] == 1 and image.ndim == 2:
        flat = flat[:, 0]
    else:
        fx = fx[:, None]
        fy = fy[:, None]
    gx = 1 - fx
    top = flat[i00] * gx + flat[i00 + dx] * fx
    i00 += dy
    bottom = flat[i00] * gx + flat[i00 + dx] * fx
    return (top * (1 - fy) + bottom * fy).astype(np.float32, copy=False)
