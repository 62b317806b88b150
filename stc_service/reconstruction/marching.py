"""A fast mesher: marching cubes on the hull's field, then Taubin smoothing.

The hull field (``hull.VoxelField``) is close to a signed distance and exact in a band
around its zero crossing, so its zero level set is the surface itself: marching cubes
(Lewiner) finds it to a fraction of a voxel in one pass over the grid, where Poisson first
turns it into points and normals and solves for a new function. The grid is closed with an
outside layer all round; on the floor the layer mirrors the first row (as
``mesh.surface_points`` does), so the sole lies on the grid's floor face. A few Taubin
steps (which do not shrink the surface) take out the voxel staircase. The body is the
largest connected component.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from stc_service.reconstruction.errors import FailureReason, ReconstructionError
from stc_service.reconstruction.hull import VoxelField
from stc_service.reconstruction.mesh import (
    compact,
    connected_components,
    face_areas,
    make_manifold,
    mesh_volume,
)


@dataclass(frozen=True)
class MarchingParams:
    """smooth_iterations : Taubin smoothing steps (0 = the raw marching-cubes surface)."""

    smooth_iterations: int = 10

    def __post_init__(self) -> None:
        if self.smooth_iterations < 0:
            raise ValueError("MarchingParams: smooth_iterations must be >= 0")


def _closed_grid(field: VoxelField) -> np.ndarray:
    v = field.values.astype(np.float32)
    padded = np.pad(v, 1, mode="constant", constant_values=-abs(float(np.abs(v).max())) - 1.0)
    bottom = v[:, :, 0]
    padded[1:-1, 1:-1, 0] = np.where(bottom > 0, -bottom, bottom)
    return padded


def marching_mesh(
    field: VoxelField, params: MarchingParams | None = None
) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
    """The closed surface of a hull field.

    field : the hull (values > 0 inside, metres)
    returns : vertices (V, 3) float64 world metres, faces (F, 3) int64 outward-facing,
        stats (components, dropped area)
    raises : ReconstructionError(MESHING_FAILED) when the field has no surface
    """
    from skimage.measure import marching_cubes

    params = params or MarchingParams()
    grid = _closed_grid(field)
    if not (grid > 0).any():
        raise ReconstructionError(FailureReason.MESHING_FAILED, "the hull field has no inside")
    verts, faces, _, _ = marching_cubes(grid, level=0.0, allow_degenerate=False)
    vertices = field.corner + (verts.astype(np.float64) - 1.0 + 0.5) * field.voxel_size
    faces = np.asarray(faces, dtype=np.int64)
    if len(faces) == 0:
        raise ReconstructionError(FailureReason.MESHING_FAILED, "marching cubes found no surface")
    if mesh_volume(vertices, faces) < 0:
        faces = faces[:, ::-1].copy()
    vertices, faces = make_manifold(vertices, faces)
    label = connected_components(faces, len(vertices))
    area = face_areas(vertices, faces)
    totals = np.bincount(label, weights=area)
    keep = label == int(np.argmax(totals))
    vertices, faces = compact(vertices, faces[keep])
    if params.smooth_iterations > 0:
        mesh = o3d.geometry.TriangleMesh(
            o3d.utility.Vector3dVector(vertices), o3d.utility.Vector3iVector(faces.astype(np.int32))
        )
        mesh = mesh.filter_smooth_taubin(number_of_iterations=params.smooth_iterations)
        vertices = np.asarray(mesh.vertices, dtype=np.float64)
    stats = {
        "mesh_components": float(len(totals)),
        "mesh_dropped_area_m2": float(area[~keep].sum()),
    }
    return vertices, faces, stats
