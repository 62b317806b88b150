"""From a voxel field to a closed body mesh, as the method does it.

1. Oriented surface points: the zero crossings of the field along grid edges, with the
   field's gradient as the outward normal.
2. Normalise: points to the unit box (:class:`UnitBox`, one transform per rig, so every
   frame of a sequence shares scale, centre and axes); the transform is kept and undone.
3. Voxel down-sampling (points and normals of a cell merged), then screened Poisson surface
   reconstruction (open3d) with fixed settings, so the same input gives the same mesh.
4. Make it manifold (double triangles dropped, pinches where two sheets touch split),
   crop to the support of the points (whole components far from every point are
   dropped), keep the body (the largest component by area) and check it is watertight.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

import numpy as np
import open3d as o3d
import pydantic.dataclasses
from pydantic import Field, PositiveFloat
from scipy.spatial import cKDTree

from stc_service.reconstruction.errors import FailureReason, ReconstructionError
from stc_service.reconstruction.hull import VolumeBox, VoxelField


@dataclass(frozen=True)
class UnitBox:
    """World <-> unit box: ``unit = (world - center) / scale``.

    center : (3,) float, world metres; scale : float, metres per unit
    """

    center: tuple[float, float, float]
    scale: float

    @classmethod
    def from_volume(cls, volume: VolumeBox) -> UnitBox:
        """The capture volume's centre, and its longest side as one unit."""
        lo, hi = np.asarray(volume.lo), np.asarray(volume.hi)
        c = 0.5 * (lo + hi)
        return cls((float(c[0]), float(c[1]), float(c[2])), float((hi - lo).max()))

    def to_unit(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) world metres -> (N, 3) unit-box coordinates."""
        return (np.asarray(points, dtype=np.float64) - np.asarray(self.center)) / self.scale

    def to_world(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) unit-box coordinates -> (N, 3) world metres."""
        return np.asarray(points, dtype=np.float64) * self.scale + np.asarray(self.center)


@pydantic.dataclasses.dataclass(frozen=True)
class MeshParams:
    """Meshing settings (lengths in world metres).

    downsample_voxel : cell of the voxel down-sampling, > 0
    poisson_depth : octree depth of Poisson over the points' bounding box (8: ~8 mm cells
        on a 1.8 m person)
    poisson_scale : bounding box enlargement of Poisson's octree
    support_distance : components whose median distance to the points exceeds this are
        dropped (Poisson's spurious sheets)
    threads : open3d threads for Poisson (1 keeps results reproducible bit for bit)
    """

    downsample_voxel: PositiveFloat = 0.005
    poisson_depth: Annotated[int, Field(ge=4, le=12)] = 8
    poisson_scale: float = 1.1
    support_distance: PositiveFloat = 0.02
    threads: int = 1


def surface_points(field: VoxelField) -> tuple[np.ndarray, np.ndarray]:
    """Zero crossings of a field along its grid edges.

    The grid is closed with one outside layer all round; on the volume's floor the layer
    mirrors the first row, so the crossing there lies on the cell face (the floor plane
    when the grid starts at z = 0).

    returns : points (N, 3) float64 world metres, normals (N, 3) float64 unit, outward
    """
    v = field.values.astype(np.float32)
    padded = np.pad(v, 1, mode="constant", constant_values=-abs(float(np.abs(v).max())) - 1.0)
    bottom = v[:, :, 0]
    padded[1:-1, 1:-1, 0] = np.where(bottom > 0, -bottom, bottom)
    gradient = np.stack(list(np.gradient(padded)), axis=-1)
    points, normals = [], []
    for axis in range(3):
        first: list[slice] = [slice(None)] * 3
        second: list[slice] = [slice(None)] * 3
        first[axis], second[axis] = slice(0, -1), slice(1, None)
        left, right = padded[tuple(first)], padded[tuple(second)]
        crossing = (left > 0) != (right > 0)
        fl, fr = left[crossing], right[crossing]
        t = (fl / (fl - fr)).astype(np.float64)
        pos = np.argwhere(crossing).astype(np.float64)
        pos[:, axis] += t
        g_left = gradient[tuple(first)][crossing]
        g_right = gradient[tuple(second)][crossing]
        grad = (1 - t)[:, None] * g_left + t[:, None] * g_right
        if axis == 2:  # the floor's crossings: the sole faces straight down
            sole = pos[:, 2] < 1.0
            grad[sole] = (0.0, 0.0, 1.0)
        points.append(pos)
        normals.append(grad)
    index = np.concatenate(points)
    grad = np.concatenate(normals).astype(np.float64)
    world = field.corner + (index - 1.0 + 0.5) * field.voxel_size
    length = np.linalg.norm(grad, axis=1, keepdims=True)
    ok = length[:, 0] > 1e-9
    return world[ok], -grad[ok] / length[ok]


def poisson_mesh(
    points: np.ndarray, normals: np.ndarray, box: UnitBox, params: MeshParams | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Down-sample and run Poisson in the unit box; the mesh comes back in world metres.

    points, normals : (N, 3) float, world metres and unit outward normals
    returns : vertices (V, 3) float64 world metres, faces (F, 3) int64
    """
    params = params or MeshParams()
    if len(points) < 100:
        raise ReconstructionError(
            FailureReason.MESHING_FAILED, f"only {len(points)} surface points, too few to mesh"
        )
    cloud = o3d.geometry.PointCloud()
    cloud.points = o3d.utility.Vector3dVector(box.to_unit(points))
    cloud.normals = o3d.utility.Vector3dVector(np.asarray(normals, dtype=np.float64))
    cloud = cloud.voxel_down_sample(params.downsample_voxel / box.scale)
    normals_ds = np.asarray(cloud.normals)
    normals_ds /= np.maximum(np.linalg.norm(normals_ds, axis=1, keepdims=True), 1e-12)
    cloud.normals = o3d.utility.Vector3dVector(normals_ds)
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        mesh, _ = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(
            cloud,
            depth=params.poisson_depth,
            scale=params.poisson_scale,
            linear_fit=False,
            n_threads=params.threads,
        )
    vertices = box.to_world(np.asarray(mesh.vertices))
    faces = drop_double_faces(np.asarray(mesh.triangles, dtype=np.int64))
    return make_manifold(vertices, faces)


def drop_double_faces(faces: np.ndarray) -> np.ndarray:
    """Remove every triangle whose three vertices another triangle also uses: (F, 3) -> (F', 3).

    Poisson's marching cubes now and then emits such a pair (a zero-thickness fin, often
    back to back); dropping both copies closes the surface again.
    """
    if len(faces) == 0:
        return faces
    key = np.sort(faces, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    keep = counts[inverse.ravel()] == 1
    degenerate = (key[:, 0] == key[:, 1]) | (key[:, 1] == key[:, 2])
    return faces[keep & ~degenerate]


def connected_components(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """Component label of every face (faces sharing a vertex are connected): (F,) int."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components as cc

    rows = np.concatenate([faces[:, 0], faces[:, 1], faces[:, 2]])
    cols = np.concatenate([faces[:, 1], faces[:, 2], faces[:, 0]])
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n_vertices, n_vertices))
    _, vertex_label = cc(graph, directed=False)
    return np.asarray(vertex_label[faces[:, 0]])


def compact(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop unreferenced vertices and re-index: -> vertices (V', 3), faces (F, 3)."""
    used = np.unique(faces)
    remap = np.full(len(vertices), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return vertices[used], remap[faces]


def face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) float, triangle areas."""
    v = vertices[faces]
    return 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)


def crop_to_support(
    vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, params: MeshParams | None = None
) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
    """Keep the body: the largest component among those that lie on the points.

    returns : vertices (V', 3), faces (F', 3), stats (components, dropped area, distances)
    raises : ReconstructionError(MESHING_FAILED) when nothing lies on the points
    """
    params = params or MeshParams()
    if len(faces) == 0:
        raise ReconstructionError(FailureReason.MESHING_FAILED, "Poisson returned no triangles")
    tree = cKDTree(points)
    distance, _ = tree.query(vertices, k=1)
    label = connected_components(faces, len(vertices))
    area = face_areas(vertices, faces)
    best, best_area = -1, 0.0
    n_components = int(label.max()) + 1
    for comp in range(n_components):
        sel = label == comp
        on_support = float(np.median(distance[faces[sel, 0]])) <= params.support_distance
        comp_area = float(area[sel].sum())
        if on_support and comp_area > best_area:
            best, best_area = comp, comp_area
    if best < 0:
        raise ReconstructionError(
            FailureReason.MESHING_FAILED, "no Poisson surface lies on the reconstructed points"
        )
    keep = label == best
    v, f = compact(vertices, faces[keep])
    stats = {
        "mesh_components": float(n_components),
        "mesh_dropped_area_m2": float(area[~keep].sum()),
        "mesh_max_support_distance_m": float(distance[np.unique(faces[keep])].max()),
    }
    return v, f, stats


def _pair_around_edge(
    vertices: np.ndarray, faces: np.ndarray, a: int, b: int, half_edges: list[tuple[int, int]]
) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    """Pair the half-edges of a non-manifold edge (a, b) into sheets.

    half_edges : (face, corner) with the corner's edge running a -> b or b -> a.
    Around the edge, a face running a -> b has the solid just before it in angle (its
    normal points to increasing angle), so it pairs with the face preceding it; the
    orientations must alternate, else the edge is left as it is.
    """
    e = vertices[b] - vertices[a]
    e = e / max(float(np.linalg.norm(e)), 1e-12)
    helper = np.array([1.0, 0.0, 0.0]) if abs(e[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u1 = np.cross(helper, e)
    u1 /= np.linalg.norm(u1)
    u2 = np.cross(e, u1)
    entries = []
    for face, corner in half_edges:
        third = faces[face, (corner + 2) % 3]
        w = vertices[third] - vertices[a]
        forward = faces[face, corner] == a
        entries.append((float(np.arctan2(w @ u2, w @ u1)), forward, (face, corner)))
    entries.sort()
    if any(entries[i][1] == entries[i - 1][1] for i in range(len(entries))):
        return []
    return [(entries[i][2], entries[i - 1][2]) for i in range(len(entries)) if entries[i][1]]


def make_manifold(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split pinches: where two sheets of a closed surface touch along an edge or at a
    vertex (Poisson does this where two thighs touch), give each sheet its own copies.

    returns : vertices (V', 3) (some duplicated), faces (F, 3) re-indexed
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components as cc

    n_faces = len(faces)
    if n_faces == 0:
        return vertices, faces
    n = int(faces.max()) + 1
    start = faces.reshape(-1)  # corner (f, k) -> its vertex, the half-edge's start
    end = faces[:, [1, 2, 0]].reshape(-1)
    key = start.astype(np.int64) * n + end
    undirected = np.minimum(start, end).astype(np.int64) * n + np.maximum(start, end)
    _, inverse, uses = np.unique(undirected, return_inverse=True, return_counts=True)
    regular = uses[inverse.ravel()] == 2
    order = np.argsort(key)
    sorted_keys = key[order]
    twin_key = end.astype(np.int64) * n + start
    pos = np.clip(np.searchsorted(sorted_keys, twin_key), 0, len(key) - 1)
    has_twin = regular & (sorted_keys[pos] == twin_key)
    h = np.flatnonzero(has_twin)
    t = order[pos[h]]
    pairs_h, pairs_t = [h], [t]
    for edge in np.flatnonzero(uses > 2):
        members = np.flatnonzero(inverse.ravel() == edge)
        a, b = int(start[members[0]]), int(end[members[0]])
        half = [(int(m) // 3, int(m) % 3) for m in members]
        for (f1, k1), (f2, k2) in _pair_around_edge(vertices, faces, a, b, half):
            pairs_h.append(np.array([3 * f1 + k1]))
            pairs_t.append(np.array([3 * f2 + k2]))
    hh, tt = np.concatenate(pairs_h), np.concatenate(pairs_t)
    # corner of the start vertex of h joins the corner of the end vertex of its twin
    next_of = lambda c: (c // 3) * 3 + (c % 3 + 1) % 3  # noqa: E731
    rows = np.concatenate([hh, next_of(hh)])
    cols = np.concatenate([next_of(tt), tt])
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(3 * n_faces, 3 * n_faces))
    _, corner_label = cc(graph, directed=False)
    new_vertex = np.zeros(corner_label.max() + 1, dtype=np.int64)
    new_vertex[corner_label] = start
    return vertices[new_vertex], corner_label.reshape(-1, 3).astype(np.int64)


def is_watertight(faces: np.ndarray) -> bool:
    """Closed, edge-manifold and consistently oriented: every directed edge appears once
    and its reverse once (an edge shared by four faces fails)."""
    if len(faces) == 0:
        return False
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    n = int(faces.max()) + 1
    key = directed[:, 0].astype(np.int64) * n + directed[:, 1]
    reverse = directed[:, 1].astype(np.int64) * n + directed[:, 0]
    # one sort answers both: no directed edge twice, and every reverse among the edges
    sorted_key = np.sort(key)
    if (sorted_key[1:] == sorted_key[:-1]).any():
        return False
    at = np.minimum(np.searchsorted(sorted_key, reverse), len(sorted_key) - 1)
    return bool((sorted_key[at] == reverse).all())


def mesh_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Signed volume enclosed by a closed mesh (m^3; > 0 for outward-facing triangles)."""
    v = vertices[faces]
    return float(np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6.0)
