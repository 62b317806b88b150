"""Body-mesh clean-up and the edge graph the geodesic computations run on.

A reconstructed mesh may carry duplicate vertices, degenerate faces, holes, non-manifold
edges and small disconnected blobs.  :func:`clean_mesh` keeps the largest connected piece
and drops what cannot carry a distance; holes and non-manifold edges are left alone (the
edge graph does not need a manifold).  :func:`coarsen_mesh` clusters vertices on a grid
so that very dense meshes stay fast; it keeps a map back to the input vertices.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components


class MeshRejected(ValueError):  # noqa: N818 (the name the service API documents)
    """The input cannot be a body mesh; ``reason`` says why and what to check."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


@dataclass(frozen=True)
class BodyMesh:
    """A cleaned triangle mesh plus the map from the caller's vertices to it.

    vertices : (N, 3) float, metres
    faces : (M, 3) int, indices into ``vertices``
    source_index : (V,) int, for each input vertex its index here, -1 where it was dropped
    """

    vertices: np.ndarray
    faces: np.ndarray
    source_index: np.ndarray

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])


def validate_input(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Check shapes and values; return ``(vertices (V,3) float64, faces (F,3) int64)``.

    Raises :class:`MeshRejected` for an empty mesh, non-finite coordinates, no faces or
    face indices outside the vertex array.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if v.size == 0:
        raise MeshRejected("empty mesh: no vertices (did reconstruction produce a surface?)")
    if v.ndim != 2 or v.shape[1] != 3:
        raise MeshRejected(f"vertices must have shape (V, 3), got {v.shape}")
    if not np.isfinite(v).all():
        n_bad = int((~np.isfinite(v)).any(axis=1).sum())
        raise MeshRejected(
            f"vertices contain NaN or inf ({n_bad} vertices); "
            "fix or drop them before skeleton extraction"
        )
    if f.size == 0:
        raise MeshRejected("mesh has no faces: a point cloud needs surface reconstruction first")
    if f.ndim != 2 or f.shape[1] != 3:
        raise MeshRejected(f"faces must be triangles with shape (F, 3), got {f.shape}")
    if not np.issubdtype(f.dtype, np.integer) and not np.array_equal(f, np.round(f)):
        raise MeshRejected("face indices must be integers")
    f = f.astype(np.int64)
    if f.min() < 0 or f.max() >= v.shape[0]:
        raise MeshRejected(
            f"face indices out of range [0, {v.shape[0]}): min {f.min()}, max {f.max()}"
        )
    return v, f


def _merge_duplicates(v: np.ndarray, tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """Merge vertices closer than ``tolerance`` (grid rounding); return (unique_v, inverse)."""
    cells = np.round(v / tolerance).astype(np.int64)
    _, first, inverse = np.unique(_row_keys(cells), return_index=True, return_inverse=True)
    return v[first], inverse.reshape(-1)


def _row_keys(cells: np.ndarray) -> np.ndarray:
    """One int64 key per row of a (N, 3) int array, equal iff the rows are equal."""
    cells = cells - cells.min(axis=0)
    span = cells.max(axis=0).astype(np.float64) + 1.0
    if float(np.prod(span)) < 2.0**62:
        return (cells[:, 0] * int(span[1]) + cells[:, 1]) * int(span[2]) + cells[:, 2]
    # huge extents (not metres): fall back to ranking the rows
    _, ranks = np.unique(cells, axis=0, return_inverse=True)
    return ranks.reshape(-1).astype(np.int64)


def _drop_bad_faces(v: np.ndarray, f: np.ndarray, min_area: float) -> np.ndarray:
    """Remove faces with repeated vertices, (near) zero area, and duplicates."""
    ok = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    f = f[ok]
    cross = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    f = f[0.5 * np.linalg.norm(cross, axis=1) > min_area]
    _, keep = np.unique(_row_keys(np.sort(f, axis=1)), return_index=True)
    return f[np.sort(keep)]


def mesh_edges(faces: np.ndarray) -> np.ndarray:
    """Unique undirected edges of a triangle mesh.

    faces : (F, 3) int -> edges : (E, 2) int with edges[:, 0] < edges[:, 1]
    """
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    e = np.sort(e, axis=1)
    n = int(e.max()) + 1 if len(e) else 1
    keys = np.sort(e[:, 0] * n + e[:, 1])
    # not np.unique: numpy 2.4's hash-based unique of int64 keys took 45 ms on a 15k-face
    # mesh's 45k edge keys, where sorting takes 3 ms
    keys = keys[np.concatenate([[True], keys[1:] != keys[:-1]])] if len(keys) else keys
    return np.stack([keys // n, keys % n], axis=1)


def edge_graph(vertices: np.ndarray, faces: np.ndarray) -> sp.csr_matrix:
    """Symmetric sparse graph of mesh edges weighted by Euclidean length (metres).

    vertices : (N, 3) float, faces : (F, 3) int -> (N, N) csr_matrix
    """
    e = mesh_edges(faces)
    w = np.linalg.norm(vertices[e[:, 0]] - vertices[e[:, 1]], axis=1)
    # a zero weight would read as "no edge" in a sparse matrix
    w = np.maximum(w, 1e-9)
    n = vertices.shape[0]
    g = sp.coo_matrix(
        (
            np.concatenate([w, w]),
            (np.concatenate([e[:, 0], e[:, 1]]), np.concatenate([e[:, 1], e[:, 0]])),
        ),
        shape=(n, n),
    )
    return g.tocsr()


def _largest_component(n: int, f: np.ndarray) -> np.ndarray:
    """Boolean mask (n,) of the vertices of the connected piece with the most faces."""
    e = mesh_edges(f)
    adj = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    _, comp = connected_components(adj, directed=False)
    faces_per_comp = np.bincount(comp[f[:, 0]], minlength=comp.max() + 1)
    return comp == int(np.argmax(faces_per_comp))


def _compact(
    v: np.ndarray, f: np.ndarray, keep_vertex: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Keep faces whose vertices are all kept and drop unreferenced vertices.

    Returns (vertices, faces, new_index (n,) with -1 for dropped vertices).
    """
    f = f[keep_vertex[f].all(axis=1)]
    used = np.zeros(v.shape[0], dtype=bool)
    used[f.reshape(-1)] = True
    new_index = np.full(v.shape[0], -1, dtype=np.int64)
    new_index[used] = np.arange(int(used.sum()))
    return v[used], new_index[f], new_index


def clean_mesh(
    vertices: np.ndarray,
    faces: np.ndarray,
    merge_tolerance: float = 1e-5,
    min_face_area: float = 1e-12,
) -> BodyMesh:
    """Validate and clean a body mesh; keep its largest connected piece.

    vertices : (V, 3) float, metres; faces : (F, 3) int.
    ``merge_tolerance`` (metres) merges duplicate vertices, faces under ``min_face_area``
    (square metres) are dropped.  Raises :class:`MeshRejected` when nothing usable is left.
    """
    v, f = validate_input(vertices, faces)
    uv, inverse = _merge_duplicates(v, merge_tolerance)
    f = _drop_bad_faces(uv, inverse[f], min_face_area)
    if len(f) == 0:
        raise MeshRejected("every face is degenerate (zero area or repeated vertices)")
    keep = _largest_component(uv.shape[0], f)
    cv, cf, new_index = _compact(uv, f, keep)
    return BodyMesh(vertices=cv, faces=cf, source_index=new_index[inverse])


def surface_area(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Total triangle area (square metres)."""
    cross = np.cross(
        vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]]
    )
    return float(0.5 * np.linalg.norm(cross, axis=1).sum())


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals, flipped as a whole to point outwards.

    vertices : (N, 3) float, faces : (F, 3) int -> (N, 3) float.  "Outwards" is decided by
    the sign of the enclosed volume, so a mesh wound inside-out still gets outer normals.
    """
    v0, v1, v2 = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    face_n = np.cross(v1 - v0, v2 - v0)
    signed_volume = float(np.einsum("ij,ij->", v0 - vertices.mean(axis=0), face_n)) / 6.0
    normals = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(normals, faces[:, k], face_n)
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    return normals if signed_volume >= 0 else -normals


def coarsen_mesh(mesh: BodyMesh, max_vertices: int) -> BodyMesh:
    """Cluster vertices on a grid until at most ``max_vertices`` remain (no-op if fewer).

    The cell size starts at half the mean vertex spacing implied by the surface area and
    grows by 10 % until the count fits.  Cluster positions are vertex means; faces that
    collapse are dropped; the largest piece is kept.  ``source_index`` of the result
    maps the *caller's* vertices (through ``mesh.source_index``) to the coarse vertices.
    """
    if mesh.n_vertices <= max_vertices:
        return mesh
    v, f = mesh.vertices, mesh.faces
    # a surface occupies fewer grid cells than area / cell^2: start small, grow by 10 %
    cell = 0.5 * float(np.sqrt(surface_area(v, f) / max_vertices))
    while True:
        cells = np.floor((v - v.min(axis=0)) / cell).astype(np.int64)
        _, cluster = np.unique(_row_keys(cells), return_inverse=True)
        cluster = cluster.reshape(-1)
        n_clusters = int(cluster.max()) + 1
        if n_clusters <= max_vertices:
            break
        cell *= 1.1
    counts = np.bincount(cluster, minlength=n_clusters).astype(np.float64)
    sums = [np.bincount(cluster, weights=v[:, k], minlength=n_clusters) for k in range(3)]
    cv = np.stack(sums, axis=1).astype(np.float64) / counts[:, None]
    cf = _drop_bad_faces(cv, cluster[f], min_area=0.0)
    keep = _largest_component(n_clusters, cf)
    kv, kf, new_index = _compact(cv, cf, keep)
    through = np.where(
        mesh.source_index >= 0, new_index[cluster[np.maximum(mesh.source_index, 0)]], -1
    )
    return BodyMesh(vertices=kv, faces=kf, source_index=through)


def winding_number(point: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> float:
    """The generalised winding number of ``point`` (3,) for the surface ``vertices`` (V, 3),
    ``faces`` (F, 3): about 1 inside a closed outward surface, 0 outside; |w| for a surface
    wound inward (solid angles, Jacobson et al. 2013).  Robust where vertex normals are not:
    skin folded into itself (a heavy thigh raised against the belly)."""
    a, b, c = (vertices[faces[:, i]] - point for i in range(3))
    la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
    det = np.einsum("ij,ij->i", a, np.cross(b, c))
    den = (
        la * lb * lc
        + np.einsum("ij,ij->i", a, b) * lc
        + np.einsum("ij,ij->i", b, c) * la
        + np.einsum("ij,ij->i", c, a) * lb
    )
    return float(np.sum(2.0 * np.arctan2(det, den)) / (4.0 * np.pi))
