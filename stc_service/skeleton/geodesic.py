"""Geodesic distances on the mesh edge graph, its centre, persistent maxima, level-set rings.

Distances are shortest paths on the edge graph (Dijkstra, ``scipy.sparse.csgraph``); they
overestimate true surface geodesics by a few per cent, consistently, so every length used
downstream is a ratio of two such distances.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree


def geodesic_distances(graph: sp.csr_matrix, sources: np.ndarray | list[int]) -> np.ndarray:
    """Shortest-path distances from each source vertex.

    graph : (N, N) csr edge graph; sources : (S,) int -> (S, N) float (inf if unreachable)
    """
    idx = np.atleast_1d(np.asarray(sources, dtype=np.int64))
    return np.atleast_2d(dijkstra(graph, directed=False, indices=idx))


def farthest_point_samples(
    graph: sp.csr_matrix, start: int, count: int
) -> tuple[np.ndarray, np.ndarray]:
    """Geodesic farthest-point sampling.

    Returns (samples (count,) int, distances (count, N) float from each sample).  The first
    sample is the vertex farthest from ``start``.
    """
    d0 = geodesic_distances(graph, [start])[0]
    samples = [int(np.argmax(d0))]
    rows = [geodesic_distances(graph, samples[-1:])[0]]
    nearest = rows[0].copy()
    for _ in range(count - 1):
        samples.append(int(np.argmax(nearest)))
        rows.append(geodesic_distances(graph, samples[-1:])[0])
        nearest = np.minimum(nearest, rows[-1])
    return np.asarray(samples, dtype=np.int64), np.vstack(rows)


def geodesic_centre(graph: sp.csr_matrix, vertices: np.ndarray, n_far: int = 6) -> int:
    """The vertex whose largest geodesic distance to the far points is smallest.

    Eccentricity on a body is attained at its extremities, so the farthest-point samples
    stand in for all vertices.  vertices : (N, 3) float (only used to pick a start).
    """
    start = int(np.argmin(np.linalg.norm(vertices - vertices.mean(axis=0), axis=1)))
    _, dist = farthest_point_samples(graph, start, n_far)
    return int(np.argmin(dist.max(axis=0)))


def persistent_maxima(graph: sp.csr_matrix, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Maxima of a vertex function ranked by topological persistence (superlevel sets).

    A maximum dies when its superlevel component merges into one with a higher maximum;
    its persistence is its value minus the merge level.  The global maximum gets
    ``values.max() - values.min()``.  values : (N,) float.
    Returns (maxima (K,) int, persistence (K,) float), most persistent first.

    Every vertex first climbs to a maximum (steepest ascent, by pointer jumping): the part
    of a basin above any level is connected to its maximum, so superlevel components only
    ever merge across basin borders, at the border edge's lower value. The merge tree is
    then a union-find over the border edges alone (tens of basins, not every vertex).
    """
    n = values.shape[0]
    coo = sp.triu(graph, k=1).tocoo()
    row, col = coo.row.astype(np.int64), coo.col.astype(np.int64)
    order = np.lexsort((np.arange(n), values))  # a total order: value, then index
    rank = np.empty(n, dtype=np.int64)
    rank[order] = np.arange(n)
    highest = rank.copy()
    np.maximum.at(highest, row, rank[col])
    np.maximum.at(highest, col, rank[row])
    basin = order[highest]  # the highest neighbour; a maximum points at itself
    while True:
        climbed = basin[basin]
        if np.array_equal(climbed, basin):
            break
        basin = climbed
    border = basin[row] != basin[col]
    level = np.minimum(values[row[border]], values[col[border]])
    merge_order = np.argsort(-level, kind="stable")
    parent: dict[int, int] = {}
    top: dict[int, int] = {}  # for a root: the vertex of its component's maximum
    vals = values.tolist()
    ranks = rank.tolist()
    deaths: dict[int, float] = {}
    for a, b, c in zip(
        basin[row[border]][merge_order].tolist(),
        basin[col[border]][merge_order].tolist(),
        level[merge_order].tolist(),
        strict=True,
    ):
        a, b = _root(parent, a), _root(parent, b)
        if a == b:
            continue
        ma, mb = top.get(a, a), top.get(b, b)
        # the lower maximum by the same total order as the ascent: mirrored tips (two feet
        # of a symmetric body) tie in value, and a tie decided otherwise lets the global
        # maximum die while the other foot's maximum is never recorded
        low, high = (ma, mb) if ranks[ma] < ranks[mb] else (mb, ma)
        deaths[low] = vals[low] - c
        parent[a] = b
        top[b] = high
    glob = int(order[-1])
    deaths[glob] = float(values.max() - values.min())
    maxima = np.fromiter(deaths.keys(), dtype=np.int64)
    pers = np.fromiter(deaths.values(), dtype=np.float64)
    keep = pers > 0
    maxima, pers = maxima[keep], pers[keep]
    ranked = np.argsort(-pers, kind="stable")
    return maxima[ranked], pers[ranked]


def _root(parent: dict[int, int], x: int) -> int:
    """Union-find root of ``x`` (absent: its own root), halving the path on the way."""
    while parent.get(x, x) != x:
        up = parent[x]
        parent[x] = parent.get(up, up)
        x = up
    return x


@dataclass(frozen=True)
class Ring:
    """One connected component of a level set {d = level} on the mesh.

    centroid : (3,) float, length-weighted centre of the curve
    length : float, curve length (metres)
    radius : float, mean distance of the curve to its centroid
    elongation : float, sqrt(second / first eigenvalue) of the curve's covariance
        (1 for a circle, near 0 for a flat, webbed or pinched loop)
    points : (P, 3) float, segment midpoints; weights : (P,) segment lengths
    """

    centroid: np.ndarray
    length: float
    radius: float
    elongation: float
    points: np.ndarray
    weights: np.ndarray


def ring_from_points(points: np.ndarray, weights: np.ndarray) -> Ring:
    """Summarise weighted curve samples (points (P,3), weights (P,)) as a :class:`Ring`."""
    w = weights / max(float(weights.sum()), 1e-12)
    c = w @ points
    d = points - c
    radius = float(w @ np.linalg.norm(d, axis=1))
    cov = (d * w[:, None]).T @ d
    ev = np.sort(np.linalg.eigvalsh(cov))[::-1]
    elong = float(np.sqrt(max(ev[1], 0.0) / ev[0])) if ev[0] > 0 else 0.0
    return Ring(c, float(weights.sum()), radius, elong, points, weights)


def robust_circle_centre(
    points: np.ndarray, weights: np.ndarray, radius: float, iterations: int = 4
) -> np.ndarray | None:
    """Centre of the circle best fitting a partial, contaminated ring.

    points : (P, 3) float, weights : (P,) float, radius : expected circle radius (metres).
    Points are projected on their best-fit plane; an algebraic circle fit is re-weighted
    by Tukey's biweight of the radial residual (cut-off half the expected radius), so a
    limb's arc wins over the trunk surface it is fused to.  None when the fit degenerates
    or its radius is implausible (outside 0.4-2.5 times ``radius``).
    """
    if len(points) < 6:
        return None
    w = weights / weights.sum()
    mean = w @ points
    d = points - mean
    _, _, vt = np.linalg.svd(d * np.sqrt(w)[:, None], full_matrices=False)
    uv = d @ vt[:2].T
    robust = np.ones(len(points))
    centre2, fitted = np.zeros(2), radius
    for _ in range(iterations):
        ww = w * robust
        a = np.column_stack([uv, np.ones(len(uv))])
        b = -(uv**2).sum(axis=1)
        sw = np.sqrt(ww)
        sol, *_ = np.linalg.lstsq(a * sw[:, None], b * sw, rcond=None)
        centre2 = -0.5 * sol[:2]
        r2 = float(centre2 @ centre2 - sol[2])
        if r2 <= 0:
            return None
        fitted = float(np.sqrt(r2))
        resid = np.abs(np.linalg.norm(uv - centre2, axis=1) - fitted) / (0.5 * radius)
        robust = np.where(resid < 1.0, (1.0 - resid**2) ** 2, 0.0)
        if robust.sum() < 3:
            return None
    if not 0.4 * radius <= fitted <= 2.5 * radius:
        return None
    return np.asarray(mean + centre2 @ vt[:2])


def merge_rings(rings: list[Ring]) -> Ring:
    """One ring made of several components (e.g. fingers at the same level)."""
    return ring_from_points(
        np.concatenate([r.points for r in rings]), np.concatenate([r.weights for r in rings])
    )


def _level_set_segments(
    vertices: np.ndarray, faces: np.ndarray, values: np.ndarray, level: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """Segments of the level set {values = level}, grouped into connected components.

    Returns (midpoints (S,3), lengths (S,), component (S,) int, crossed-edge keys (S,2) int,
    number of components).  An edge key is ``min(i, j) * N + max(i, j)``.
    """
    fv = values[faces]
    above = fv >= level
    n_above = above.sum(axis=1)
    cross = (n_above == 1) | (n_above == 2)
    if not cross.any():
        empty = np.zeros((0, 3))
        return empty, np.zeros(0), np.zeros(0, np.int64), np.zeros((0, 2), np.int64), 0
    f = faces[cross]
    fv, above = fv[cross], above[cross]
    # the lone vertex (the one on its own side) and the two edges leaving it are crossed
    lone = np.where(n_above[cross] == 1, np.argmax(above, axis=1), np.argmin(above, axis=1))
    rows = np.arange(len(f))
    a = f[rows, lone]
    b = f[rows, (lone + 1) % 3]
    c = f[rows, (lone + 2) % 3]
    va, vb, vc = fv[rows, lone], fv[rows, (lone + 1) % 3], fv[rows, (lone + 2) % 3]
    tb = (level - va) / (vb - va)
    tc = (level - va) / (vc - va)
    pb = vertices[a] + tb[:, None] * (vertices[b] - vertices[a])
    pc = vertices[a] + tc[:, None] * (vertices[c] - vertices[a])
    mid = 0.5 * (pb + pc)
    seg_len = np.linalg.norm(pc - pb, axis=1) + 1e-12
    n = vertices.shape[0]
    eb = np.minimum(a, b) * n + np.maximum(a, b)
    ec = np.minimum(a, c) * n + np.maximum(a, c)
    keys, inv = unique_inverse(np.concatenate([eb, ec]))
    m = len(f)
    n_comp, edge_comp = _components(len(keys), inv[:m], inv[m:])
    return mid, seg_len, edge_comp[inv[:m]], np.stack([eb, ec], axis=1), n_comp


def unique_inverse(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(values, return_inverse=True)`` for (n,) integers, by one sort: numpy
    2.4's hash-based unique costs several times more on the small int64 arrays of a level
    set (tens to hundreds of keys, a thousand calls a frame)."""
    if len(values) == 0:
        return values.copy(), np.zeros(0, dtype=np.intp)
    order = np.argsort(values, kind="stable")
    ordered = values[order]
    first = np.empty(len(values), dtype=bool)
    first[0] = True
    np.not_equal(ordered[1:], ordered[:-1], out=first[1:])
    inverse = np.empty(len(values), dtype=np.intp)
    inverse[order] = np.cumsum(first) - 1
    return ordered[first], inverse


def _components(n_nodes: int, a: np.ndarray, b: np.ndarray) -> tuple[int, np.ndarray]:
    """Connected components of the graph on ``n_nodes`` nodes with edges ``(a[i], b[i])``.

    Returns (count, labels (n_nodes,) int), numbered in the order of each component's
    smallest node, as ``scipy.sparse.csgraph.connected_components`` numbers them. A level
    set has tens of segments: building a sparse matrix cost more than this union-find
    (each node hooked to the smallest root it touches, then pointer jumping).
    """
    parent = np.arange(n_nodes)
    while True:
        root_a, root_b = parent[a], parent[b]
        if np.array_equal(root_a, root_b):
            break
        low = np.minimum(root_a, root_b)
        np.minimum.at(parent, root_a, low)
        np.minimum.at(parent, root_b, low)
        while True:
            jumped = parent[parent]
            if np.array_equal(jumped, parent):
                break
            parent = jumped
    roots, labels = unique_inverse(parent)
    return len(roots), labels


def level_set_rings(
    vertices: np.ndarray, faces: np.ndarray, values: np.ndarray, level: float
) -> list[Ring]:
    """Connected components of the level set {values = level}, as :class:`Ring` s.

    vertices : (N, 3) float; faces : (F, 3) int (pre-filter to the faces of interest for
    speed); values : (N,) float.  Each crossing triangle contributes one segment; segments
    sharing a crossed mesh edge belong to the same component.
    """
    mid, seg_len, comp, _, n_comp = _level_set_segments(vertices, faces, values, level)
    return [
        ring_from_points(mid[comp == k], seg_len[comp == k])
        for k in range(n_comp)
        if (comp == k).any()
    ]


def ring_through_edge(
    vertices: np.ndarray,
    faces: np.ndarray,
    values: np.ndarray,
    level: float,
    edge: tuple[int, int],
    merge_radius: float = 0.0,
    gap: float = 0.0,
) -> Ring | None:
    """The level-set component that crosses mesh edge ``edge`` (e.g. a geodesic path edge).

    Components whose centroid lies within ``merge_radius`` of that one's are merged in
    (fingers or toes cut by the same level); open pieces (ending on holes) that come
    within ``gap`` metres of an open chosen piece are merged too (a ring broken by
    holes).  Falls back to the component nearest the edge midpoint when the edge itself
    is not crossed (ties).  None if nothing crosses.
    """
    mid, seg_len, comp, keys, n_comp = _level_set_segments(vertices, faces, values, level)
    if n_comp == 0:
        return None
    n = vertices.shape[0]
    i, j = min(edge), max(edge)
    hit = (keys == i * n + j).any(axis=1)
    if hit.any():
        chosen = int(comp[np.argmax(hit)])
    else:
        target = 0.5 * (vertices[i] + vertices[j])
        chosen = int(comp[np.argmin(np.linalg.norm(mid - target, axis=1))])
    take = comp == chosen
    if n_comp == 1 or (merge_radius <= 0 and gap <= 0):
        return ring_from_points(mid[take], seg_len[take])
    # a piece is open where it ends on a hole: one of its crossed edges belongs to one face
    _, key_inv = unique_inverse(keys.reshape(-1))
    key_count = np.bincount(key_inv)
    seg_open = (key_count[key_inv.reshape(-1, 2)] == 1).any(axis=1)
    comp_open = np.zeros(n_comp, dtype=bool)
    comp_open[comp[seg_open]] = True
    centre = (seg_len[take] @ mid[take]) / seg_len[take].sum()
    pending = [k for k in range(n_comp) if k != chosen and (comp == k).any()]
    grew = True
    while grew and pending:
        grew = False
        tree = cKDTree(mid[take]) if gap > 0 else None
        for k in list(pending):
            sel = comp == k
            c = (seg_len[sel] @ mid[sel]) / seg_len[sel].sum()
            near = bool(np.linalg.norm(c - centre) < merge_radius)
            if not near and tree is not None and comp_open[k] and comp_open[chosen]:
                near = bool(tree.query(mid[sel], k=1)[0].min() < gap)
            if near:
                take |= sel
                pending.remove(k)
                grew = True
    return ring_from_points(mid[take], seg_len[take])
