"""Webbed meshes for the skeleton tests and benchmarks: a visual hull of a posed body.

The body is voxelised, carved from its orthographic silhouettes in the views of a studio
ring (:func:`view_directions`) and turned back into a surface by marching cubes
(scikit-image). Like a studio reconstruction, the hull webs the crotch and the armpits and
fuses arms that touch the trunk. No tests here.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage


class HullUnavailableError(ImportError):
    """scikit-image (marching cubes) is missing: ``pip install scikit-image``."""


def surface_samples(vertices: np.ndarray, faces: np.ndarray, spacing: float) -> np.ndarray:
    """Points on every triangle no farther apart than ``spacing`` (m).

    vertices : (V, 3) float; faces : (F, 3) int. Returns (P, 3) float, the vertices first.
    """
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    longest = np.max(
        [
            np.linalg.norm(b - a, axis=1),
            np.linalg.norm(c - a, axis=1),
            np.linalg.norm(c - b, axis=1),
        ],
        axis=0,
    )
    steps = np.maximum(1, np.ceil(longest / spacing).astype(int))
    out = [vertices]
    for k in np.unique(steps):
        sel = steps == k
        u, w = np.meshgrid(np.arange(k + 1), np.arange(k + 1), indexing="ij")
        keep = (u + w) <= k
        u, w = u[keep] / k, w[keep] / k
        bary = np.stack([1 - u - w, u, w])
        out.append(
            np.einsum("kp,fkc->fpc", bary, np.stack([a[sel], b[sel], c[sel]], axis=1)).reshape(
                -1, 3
            )
        )
    return np.concatenate(out)


def view_directions(
    n_around: int = 16, elevations_deg: tuple[float, ...] = (0.0, 25.0, 50.0)
) -> np.ndarray:
    """Unit viewing directions of a studio ring (one from above, rings around): (D, 3)."""
    dirs = [[0.0, 0.0, -1.0]]
    for k, elevation in enumerate(np.radians(elevations_deg)):
        az = np.radians(np.arange(n_around) * 360.0 / n_around + (11.25 if k % 2 else 0.0))
        dirs += [
            [np.cos(elevation) * np.cos(t), np.cos(elevation) * np.sin(t), -np.sin(elevation)]
            for t in az
        ]
    return np.asarray(dirs)


def visual_hull(
    vertices: np.ndarray, faces: np.ndarray, voxel: float = 0.01, close_voxels: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """A visual hull of a closed mesh: (vertices (N, 3) float m, faces (M, 3) int64).

    vertices : (V, 3) float, metres; faces : (F, 3) int. The body is voxelised (surface
    samples, holes filled); a voxel of the bounding grid is kept when its orthographic
    projection falls on the body's silhouette in every view of :func:`view_directions`
    (49 views); marching cubes gives the surface. ``close_voxels`` > 0 also closes the
    hull morphologically (a cruder hull: gaps that narrow fuse).
    Raises :class:`HullUnavailableError` without scikit-image.
    """
    try:
        from skimage import measure
    except ImportError as exc:
        raise HullUnavailableError(
            "visual_hull needs scikit-image for marching cubes: pip install scikit-image"
        ) from exc
    pts = surface_samples(vertices, faces, 0.5 * voxel)
    pad = 3 + close_voxels
    lo = pts.min(axis=0) - pad * voxel
    idx = np.floor((pts - lo) / voxel).astype(int)
    body = np.zeros(idx.max(axis=0) + pad + 1, dtype=bool)
    body[tuple(idx.T)] = True
    body = ndimage.binary_fill_holes(body)
    centres = (np.stack(np.nonzero(np.ones_like(body)), axis=1) + 0.5) * voxel
    inside = np.ones(len(centres), dtype=bool)
    body_centres = centres[body.reshape(-1)]
    for d in view_directions():
        u = np.cross(d, [0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.cross(d, [1.0, 0.0, 0.0])
        u /= np.linalg.norm(u)
        plane = np.stack([u, np.cross(d, u)], axis=1)
        q = np.floor(body_centres @ plane / voxel).astype(int)
        q0 = q.min(axis=0)
        silhouette = np.zeros(q.max(axis=0) - q0 + 1, dtype=bool)
        silhouette[tuple((q - q0).T)] = True
        todo = np.flatnonzero(inside)
        qc = np.floor(centres[todo] @ plane / voxel).astype(int) - q0
        ok = (qc >= 0).all(axis=1) & (qc < silhouette.shape).all(axis=1)
        seen = np.zeros(len(todo), dtype=bool)
        seen[ok] = silhouette[tuple(qc[ok].T)]
        inside[todo[~seen]] = False
    hull = inside.reshape(body.shape)
    if close_voxels:
        r = close_voxels
        ball = (np.mgrid[-r : r + 1, -r : r + 1, -r : r + 1] ** 2).sum(axis=0) <= r * r
        hull = ndimage.binary_closing(hull, structure=ball)
    verts, tris, _, _ = measure.marching_cubes(hull.astype(np.float32), 0.5)
    return verts * voxel + lo, tris.astype(np.int64)
