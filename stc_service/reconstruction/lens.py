"""The lens model: OpenCV's pinhole camera with its distortion, the one copy of it.

``dist`` holds 0, 4, 5, 8, 12 or 14 coefficients, in OpenCV's order
(k1, k2, p1, p2[, k3[, k4, k5, k6[, s1, s2, s3, s4[, tx, ty]]]]): radial (rational with
k4..k6), tangential, thin prism; the tilted-sensor terms (tx, ty) go to
``cv2.projectPoints`` itself. ``tests/test_lens_model.py`` pins this model against
``cv2.projectPoints`` for every count, and the simulator's renderer (which may not import
``stc_service``) against this one. Like OpenCV, the skew ``K[0, 1]`` is ignored.
"""

from __future__ import annotations

import numpy as np

COEFFICIENT_COUNTS = (0, 4, 5, 8, 12, 14)


def check_coefficients(dist: np.ndarray) -> np.ndarray:
    """The coefficients as a flat float64 array; ValueError for a count OpenCV does not take."""
    d = np.asarray(dist, dtype=np.float64).ravel()
    if len(d) not in COEFFICIENT_COUNTS:
        raise ValueError(
            f"{len(d)} distortion coefficients; the OpenCV model takes "
            f"{', '.join(map(str, COEFFICIENT_COUNTS))}"
        )
    return d


def distort(
    x: np.ndarray,
    y: np.ndarray,
    dist: np.ndarray,
    focal: tuple[np.ndarray | float, np.ndarray | float],
    centre: tuple[np.ndarray | float, np.ndarray | float],
) -> tuple[np.ndarray, np.ndarray]:
    """Normalised undistorted coordinates -> pixels.

    x, y : (N,) float (float32 stays float32)
    dist : (C,) one camera's coefficients, or (N, C) one row per point (C in
        ``COEFFICIENT_COUNTS``)
    focal : (fx, fy), centre : (cx, cy); scalars, or (N,) per point
    returns : u (N,), v (N,)
    """
    d = np.asarray(dist)
    count = d.shape[-1] if d.ndim else 0
    if count not in COEFFICIENT_COUNTS:
        raise ValueError(f"{count} distortion coefficients; the OpenCV model takes 0-14")
    if count == 14 and d.ndim == 1 and np.any(d[12:]):
        K = np.array([[focal[0], 0.0, centre[0]], [0.0, focal[1], centre[1]], [0.0, 0.0, 1.0]])
        return _tilted(x, y, d, K)

    def coef(i: int) -> np.ndarray | float:
        if i >= count:
            return 0.0
        c = d[..., i]
        return x.dtype.type(c) if d.ndim == 1 else c

    k1, k2, p1, p2, k3, k4, k5, k6 = (coef(i) for i in range(8))
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    if count >= 8:
        radial = radial / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xy2 = 2 * x * y
    xd = x * radial + p1 * xy2 + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + p2 * xy2
    if count >= 12:
        s1, s2, s3, s4 = (coef(i) for i in range(8, 12))
        r4 = r2 * r2
        xd = xd + s1 * r2 + s2 * r4
        yd = yd + s3 * r2 + s4 * r4
    fx, fy, cx, cy = (x.dtype.type(c) if np.ndim(c) == 0 else c for c in (*focal, *centre))
    return fx * xd + cx, fy * yd + cy


def _tilted(
    x: np.ndarray, y: np.ndarray, dist: np.ndarray, K: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The tilted-sensor model, through OpenCV itself (one camera, scalar K)."""
    import cv2

    homogeneous = np.column_stack([x, y, np.ones_like(x)]).astype(np.float64)
    uv, _ = cv2.projectPoints(homogeneous, np.zeros(3), np.zeros(3), K, dist.astype(np.float64))
    uv = np.asarray(uv, dtype=x.dtype).reshape(-1, 2)
    return uv[:, 0], uv[:, 1]


def project_normalized(normalized: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Undistorted normalised points (N, 2) -> pixels (N, 2), one camera (K (3, 3))."""
    pts = np.asarray(normalized)
    u, v = distort(
        pts[:, 0], pts[:, 1], check_coefficients(dist), (K[0, 0], K[1, 1]), (K[0, 2], K[1, 2])
    )
    return np.column_stack([u, v])
