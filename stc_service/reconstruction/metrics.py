"""How close a reconstructed mesh is to a reference surface, and whether its limbs separate.

Surface distance alone hides webbing (a thin sheet between the legs costs little area), so
two topology measures go with it: the geodesic-over-straight distance between two body
points (knee to knee, hand to hip: a web gives a shortcut), and the area of the mesh that
lies far from the reference surface.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree


@dataclass(frozen=True)
class SurfaceDistance:
    """Distances between two surfaces, metres, from area-uniform samples.

    to_reference : mean distance of the mesh's samples to the reference
    from_reference : mean distance of the reference's samples to the mesh
    symmetric : the mean of the two
    p95 : 95th percentile over both directions; worst : maximum over both
    far_area_fraction : share of the mesh's area farther than ``far`` from the reference
    """

    to_reference: float
    from_reference: float
    symmetric: float
    p95: float
    worst: float
    far_area_fraction: float


def sample_surface(
    vertices: np.ndarray, faces: np.ndarray, count: int, rng: np.random.Generator
) -> np.ndarray:
    """Area-uniform random points on a triangle mesh: (count, 3) float64."""
    v = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    area = 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)
    tri = rng.choice(len(area), size=count, p=area / area.sum())
    r1, r2 = rng.random(count), rng.random(count)
    s = np.sqrt(r1)
    w = np.column_stack([1 - s, s * (1 - r2), s * r2])
    return np.einsum("nk,nkc->nc", w, v[tri])


def _distance_to(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor.from_numpy(np.ascontiguousarray(vertices, dtype=np.float32)),
        o3d.core.Tensor.from_numpy(np.ascontiguousarray(faces, dtype=np.uint32)),
    )
    query = o3d.core.Tensor.from_numpy(np.ascontiguousarray(points, dtype=np.float32))
    return np.asarray(scene.compute_distance(query).numpy(), dtype=np.float64)


def surface_distance(
    vertices: np.ndarray,
    faces: np.ndarray,
    ref_vertices: np.ndarray,
    ref_faces: np.ndarray,
    *,
    rng: np.random.Generator,
    samples: int = 20000,
    far: float = 0.015,
) -> SurfaceDistance:
    """Both-ways surface distance between a mesh and a reference mesh (world metres)."""
    a = sample_surface(vertices, faces, samples, rng)
    b = sample_surface(ref_vertices, ref_faces, samples, rng)
    d_ab = _distance_to(ref_vertices, ref_faces, a)
    d_ba = _distance_to(vertices, faces, b)
    both = np.concatenate([d_ab, d_ba])
    return SurfaceDistance(
        to_reference=float(d_ab.mean()),
        from_reference=float(d_ba.mean()),
        symmetric=float(0.5 * (d_ab.mean() + d_ba.mean())),
        p95=float(np.percentile(both, 95)),
        worst=float(both.max()),
        far_area_fraction=float((d_ab > far).mean()),
    )


def edge_graph(vertices: np.ndarray, faces: np.ndarray) -> sp.csr_matrix:
    """(V, V) symmetric sparse graph of mesh edges weighted by length."""
    f = np.asarray(faces)
    i = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
    j = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    w = np.linalg.norm(vertices[i] - vertices[j], axis=1)
    n = len(vertices)
    graph = sp.coo_matrix((w, (i, j)), shape=(n, n)).tocsr()
    return graph.maximum(graph.T).tocsr()


def geodesic_ratio(
    vertices: np.ndarray, faces: np.ndarray, point_a: np.ndarray, point_b: np.ndarray
) -> float:
    """Geodesic (edge-graph) over straight-line distance between the surface points nearest
    to ``point_a`` and ``point_b`` (3,); inf when they lie on different components."""
    vertices = np.asarray(vertices, dtype=np.float64)
    tree = cKDTree(vertices)
    _, ia = tree.query(point_a)
    _, ib = tree.query(point_b)
    d = dijkstra(edge_graph(vertices, faces), indices=int(ia), min_only=True)
    straight = float(np.linalg.norm(vertices[ia] - vertices[ib]))
    return float(d[int(ib)] / max(straight, 1e-9))
