"""Mesh clean-up, geodesics and semantic segmentation of the STC skeleton core.

Ground truth comes from the simulated MakeHuman body (drivers.sim.body): its posed joints
and its skin weights (the bone that moves a vertex most tells which body part it is on).
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from drivers.sim.actions import make_action
from drivers.sim.body import BODY_SHAPES, BodyModel, PosedBody, load_body_asset
from stc_service.skeleton.geodesic import (
    geodesic_distances,
    level_set_rings,
    persistent_maxima,
    robust_circle_centre,
    unique_inverse,
)
from stc_service.skeleton.initial import EXPECTED_PATCH_EDGES, check_patch_graph
from stc_service.skeleton.joints import Joint
from stc_service.skeleton.mesh import MeshRejected, clean_mesh, coarsen_mesh, edge_graph
from stc_service.skeleton.segment import (
    HEAD_FROM_CENTRAL,
    HEAD_FROM_UPRIGHT,
    Limb,
    Part,
    SegmentParams,
    label_extremities,
    patch_adjacency,
    segment_body,
)


@functools.cache
def _body(shape: str) -> BodyModel:
    return BodyModel(load_body_asset(), BODY_SHAPES[shape])


def _posed(shape: str, action: str, t: float) -> PosedBody:
    body = _body(shape)
    return body.pose(make_action(action, body).pose_at(t))


def _bone_part(name: str) -> Part | None:
    """The body part a MakeHuman bone moves (None for bones we do not score)."""
    side = name[-1] if name[-2:] in (".L", ".R") else ""
    table = [
        (("upperarm",), {"L": Part.UPPER_ARM_L, "R": Part.UPPER_ARM_R}),
        (("lowerarm",), {"L": Part.FOREARM_L, "R": Part.FOREARM_R}),
        (("wrist", "finger", "metacarpal", "thumb"), {"L": Part.HAND_L, "R": Part.HAND_R}),
        (("upperleg",), {"L": Part.THIGH_L, "R": Part.THIGH_R}),
        (("lowerleg",), {"L": Part.SHIN_L, "R": Part.SHIN_R}),
        (("foot", "toe"), {"L": Part.FOOT_L, "R": Part.FOOT_R}),
    ]
    for prefixes, parts in table:
        if side and name.startswith(prefixes):
            return parts[side]
    if name.startswith(
        ("head", "jaw", "eye", "tongue", "special", "levator", "oris", "temporalis")
    ):
        return Part.HEAD
    return None


def _true_parts() -> np.ndarray:
    """(V,) Part of each body vertex from its dominant skin weight, -1 where unscored."""
    asset = load_body_asset()
    dominant = asset.weight_bones[np.arange(len(asset.weights)), np.argmax(asset.weights, axis=1)]
    parts = [_bone_part(n) for n in asset.bone_names]
    return np.array([-1 if parts[b] is None else int(parts[b]) for b in dominant])


# --- geodesic building blocks -------------------------------------------------------------


def _path_graph(n: int):
    import scipy.sparse as sp

    i = np.arange(n - 1)
    g = sp.coo_matrix((np.ones(n - 1), (i, i + 1)), shape=(n, n))
    return (g + g.T).tocsr()


def test_persistent_maxima_of_a_known_function() -> None:
    # maxima at 2 (value 5) and 6 (value 3); the valley between them is at value 1
    values = np.array([0.0, 2.0, 5.0, 2.0, 1.0, 2.5, 3.0, 0.5])
    maxima, persistence = persistent_maxima(_path_graph(len(values)), values)
    assert maxima.tolist()[:2] == [2, 6]
    assert persistence[0] == pytest.approx(5.0)
    assert persistence[1] == pytest.approx(2.0)
    assert len(maxima) == 2


def _cylinder(radius: float, height: float, n_around: int = 48, n_up: int = 40):
    """Open cylinder around the z axis: (vertices, faces)."""
    a = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
    z = np.linspace(0, height, n_up)
    v = np.array([[radius * np.cos(t), radius * np.sin(t), h] for h in z for t in a])
    faces = []
    for i in range(n_up - 1):
        for j in range(n_around):
            p, q = i * n_around + j, i * n_around + (j + 1) % n_around
            faces += [[p, q, p + n_around], [q, q + n_around, p + n_around]]
    return v, np.array(faces)


@pytest.mark.parametrize("size", [0, 1, 7, 300])
def test_unique_inverse_is_numpys_unique(size: int) -> None:
    """The level sets' sort-based unique gives numpy's unique keys and inverse, in order."""
    values = np.random.default_rng(size).integers(0, max(size // 3, 1), size).astype(np.int64)
    keys, inverse = unique_inverse(values)
    expected_keys, expected_inverse = np.unique(values, return_inverse=True)
    assert np.array_equal(keys, expected_keys) and keys.dtype == expected_keys.dtype
    assert np.array_equal(inverse, expected_inverse.reshape(-1))
    assert np.array_equal(keys[inverse], values)


def test_level_set_ring_on_a_cylinder_is_its_cross_section() -> None:
    v, f = _cylinder(0.05, 0.6)
    ring = level_set_rings(v, f, v[:, 2], 0.31)
    assert len(ring) == 1
    assert np.linalg.norm(ring[0].centroid - [0, 0, 0.31]) < 1e-3
    assert ring[0].radius == pytest.approx(0.05, rel=0.01)
    assert ring[0].length == pytest.approx(2 * np.pi * 0.05, rel=0.01)
    assert ring[0].elongation > 0.98


def test_edge_graph_geodesic_along_a_cylinder() -> None:
    v, f = _cylinder(0.05, 0.6)
    d = geodesic_distances(edge_graph(v, f), [0])[0]
    top = np.argmax(v[:, 2] - 1e-3 * np.abs(np.arctan2(v[:, 1], v[:, 0])))
    # straight up the side: the edge graph is exact along its grid lines
    assert d[top] == pytest.approx(0.6, rel=0.01)


def test_robust_circle_finds_an_arc_fused_to_a_wall() -> None:
    rng = np.random.default_rng(3)
    t = np.linspace(-5 / 6 * np.pi, 5 / 6 * np.pi, 60)
    arc = np.c_[0.3 + 0.04 * np.cos(t), 0.04 * np.sin(t), np.zeros_like(t)]
    # what trimming leaves of the trunk an arm is fused to: a strip beside the arm's gap
    wall = np.c_[np.full(40, 0.257), np.linspace(-0.06, 0.06, 40), np.zeros(40)]
    pts = np.concatenate([arc, wall]) + rng.normal(0, 0.0005, (100, 3))
    plain_centroid = pts.mean(axis=0)
    centre = robust_circle_centre(pts, np.ones(len(pts)), 0.04)
    assert centre is not None
    assert np.linalg.norm(centre - [0.3, 0, 0]) < 0.005
    assert np.linalg.norm(plain_centroid - [0.3, 0, 0]) > 0.01


# --- clean-up -----------------------------------------------------------------------------


def test_clean_mesh_merges_duplicates_drops_degenerate_faces_and_blobs() -> None:
    posed = _posed("default", "walk", 0.0)
    v, f = posed.vertices.astype(np.float64), posed.faces.astype(np.int64)
    n = len(v)
    # duplicate every vertex of the first 500 faces, a degenerate face, a blob far away
    dup_faces = f[:500] + n
    blob_v, blob_f = _cylinder(0.02, 0.05, 8, 3)
    verts = np.concatenate([v, v, blob_v + [2.0, 0, 0]])
    faces = np.concatenate([f[500:], dup_faces, [[0, 0, 1]], blob_f + 2 * n])
    cleaned = clean_mesh(verts, faces)
    assert cleaned.n_vertices == n
    assert len(cleaned.faces) == len(f)
    assert (cleaned.source_index[2 * n :] == -1).all()
    # a vertex and its duplicate map to the same clean vertex
    touched = np.unique(f[:500])
    assert np.array_equal(cleaned.source_index[touched], cleaned.source_index[touched + n])


@pytest.mark.parametrize(
    ("vertices", "faces", "reason"),
    [
        (np.zeros((0, 3)), np.zeros((0, 3), int), "empty"),
        (np.array([[0, 0, 0], [1, 0, 0], [np.nan, 1, 0]]), np.array([[0, 1, 2]]), "NaN"),
        (np.random.default_rng(0).normal(size=(50, 3)), np.zeros((0, 3), int), "no faces"),
        (np.eye(3), np.array([[0, 1, 5]]), "out of range"),
    ],
)
def test_clean_mesh_rejects_unusable_input(vertices, faces, reason: str) -> None:
    with pytest.raises(MeshRejected, match=reason):
        clean_mesh(vertices, faces)


def test_coarsen_mesh_bounds_vertices_and_maps_every_input_vertex() -> None:
    posed = _posed("default", "arm-stretch", 0.0)
    cleaned = clean_mesh(posed.vertices, posed.faces)
    coarse = coarsen_mesh(cleaned, 4000)
    assert 2500 < coarse.n_vertices <= 4000
    assert (coarse.source_index >= 0).mean() > 0.999
    # each input vertex maps to a coarse vertex nearby (within about one cell)
    mapped = coarse.source_index >= 0
    gap = np.linalg.norm(
        posed.vertices[mapped] - coarse.vertices[coarse.source_index[mapped]], axis=1
    )
    assert np.percentile(gap, 99) < 0.03


# --- segmentation -------------------------------------------------------------------------

_TIPS = {
    Limb.HEAD: Joint.HEAD,
    Limb.ARM_L: Joint.HAND_LEFT,
    Limb.ARM_R: Joint.HAND_RIGHT,
    Limb.LEG_L: Joint.FOOT_LEFT,
    Limb.LEG_R: Joint.FOOT_RIGHT,
}


@pytest.mark.parametrize(
    ("shape", "action", "t", "yaw_deg", "facing"),
    [
        ("default", "arm-stretch", 0.0, 0.0, (0, 1, 0)),  # arms down
        ("default", "arm-stretch", 1.2, 0.0, (0, 1, 0)),  # arms overhead
        ("tall-male", "walk", 1.0, 0.0, (0, 1, 0)),
        ("broad", "squat", 1.5, 0.0, (0, 1, 0)),
        # turned away from the given facing: left/right must come from the body itself
        ("default", "walk", 1.0, 150.0, (0, 1, 0)),
        ("short-slim", "arm-stretch", 2.1, -90.0, (1, 0, 0)),
    ],
)
def test_extremities_are_labelled_with_the_right_side(shape, action, t, yaw_deg, facing) -> None:
    posed = _posed(shape, action, t)
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    verts, joints = posed.vertices @ rot.T, posed.joints @ rot.T
    seg = segment_body(clean_mesh(verts, posed.faces), SegmentParams(), np.asarray(facing, float))
    for limb, joint in _TIPS.items():
        field = seg.limbs[limb]
        assert field is not None
        tip = seg.mesh.vertices[field.tip]
        # the tip is the end of the right limb: nearer its own end joint than any other
        dists = {j: np.linalg.norm(tip - joints[j]) for j in _TIPS.values()}
        assert min(dists, key=dists.get) == joint, (
            limb,
            {k.name: round(v, 3) for k, v in dists.items()},
        )
        assert dists[joint] < 0.15
    true_forward = rot @ np.array([0.0, 1.0, 0.0])
    assert float(seg.forward @ true_forward) > 0.9


@pytest.mark.parametrize(
    ("shape", "action", "t"),
    [("default", "arm-stretch", 2.1), ("tall-male", "walk", 2.0), ("short-slim", "squat", 0.8)],
)
def test_patches_agree_with_the_skin_weights(shape, action, t) -> None:
    posed = _posed(shape, action, t)
    cleaned = clean_mesh(posed.vertices, posed.faces)
    seg = segment_body(cleaned, SegmentParams(), np.array([0.0, 1.0, 0.0]))
    labels = np.full(len(posed.vertices), -1)
    ok = cleaned.source_index >= 0
    labels[ok] = seg.labels[cleaned.source_index[ok]]
    truth = _true_parts()
    scored = truth >= 0
    agreement = float((labels[scored] == truth[scored]).mean())
    print(
        f"{shape} {action}@{t}: patch labels agree with skin weights "
        f"on {agreement:.1%} of limb vertices"
    )
    assert agreement > 0.85
    # each limb patch is mostly right (no patch swapped with its mirror)
    for part in Part:
        if part in (Part.UPPER_TORSO, Part.LOWER_TORSO):
            continue
        mine = labels == part
        assert mine.any()
        # the knee and elbow cuts are level sets, the skin-weight borders are not: 0.6
        assert float((truth[mine] == part).mean()) > 0.6, part.name


def _layout(head: np.ndarray, hands: np.ndarray, feet: np.ndarray) -> np.ndarray:
    """Geodesic distances (5, 5) between tips of a stick body: tips in order head, hand,
    hand, foot, foot, every path through a trunk point at ``hands``/``feet`` lengths."""
    to_trunk = np.array([head, hands[0], hands[1], feet[0], feet[1]])
    return to_trunk[:, None] + to_trunk[None, :] - 2 * np.diag(to_trunk)


def test_extremity_labels_fall_back_to_the_central_tip_when_girth_misleads() -> None:
    pairwise = _layout(np.array(0.35), np.array([0.6, 0.65]), np.array([1.05, 1.1]))
    # the head's tip in the mouth measures no girth; a foot is "widest"
    girth = np.array([0.033, 0.033, 0.033, 0.039, 0.038])
    lab = label_extremities(pairwise, girth)
    assert lab.head == 0 and set(lab.hands) == {1, 2} and set(lab.feet) == {3, 4}
    assert HEAD_FROM_CENTRAL in lab.problems
    # a clearly widest head is kept and nothing is flagged
    clear = label_extremities(pairwise, np.array([0.09, 0.033, 0.033, 0.039, 0.038]))
    assert clear.head == 0 and clear.problems == ()


def test_extremity_labels_reject_a_layout_no_body_has() -> None:
    pairwise = _layout(np.array(0.35), np.array([1.0, 1.05]), np.array([1.05, 1.1]))
    with pytest.raises(MeshRejected, match="layout fits no body"):
        label_extremities(pairwise, np.array([0.09, 0.033, 0.033, 0.039, 0.038]))


def test_clean_body_has_the_paper_patch_graph() -> None:
    posed = _posed("default", "arm-stretch", 2.1)
    cleaned = clean_mesh(posed.vertices, posed.faces)
    seg = segment_body(cleaned, SegmentParams(), np.array([0.0, 1.0, 0.0]))
    adj = patch_adjacency(seg.labels, cleaned.faces)
    degree = adj.sum(axis=1)
    assert int(np.argmax(degree)) == Part.UPPER_TORSO and degree[Part.UPPER_TORSO] == 4
    assert np.flatnonzero(degree == 3).tolist() == [Part.LOWER_TORSO]
    assert int(np.triu(adj).sum()) == len(EXPECTED_PATCH_EDGES)
    assert check_patch_graph(seg.labels, cleaned.faces) == []


def test_patch_graph_check_reports_a_fused_arm() -> None:
    posed = _posed("default", "arm-stretch", 2.1)
    cleaned = clean_mesh(posed.vertices, posed.faces)
    seg = segment_body(cleaned, SegmentParams(), np.array([0.0, 1.0, 0.0]))
    labels = seg.labels.copy()
    # relabel a strip of lower torso next to the left forearm: a forearm touching the hip
    forearm = np.flatnonzero(labels == Part.FOREARM_L)
    labels[forearm[: len(forearm) // 4]] = Part.LOWER_TORSO
    problems = check_patch_graph(labels, cleaned.faces)
    assert any("lower_torso" in p for p in problems)


@pytest.mark.parametrize("seed", range(4))
def test_level_set_components_number_like_scipy(seed: int) -> None:
    """The level sets' union-find gives scipy's components, numbered alike: random graphs
    of rings, paths and isolated nodes, as a level set of a few limbs has."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    from stc_service.skeleton.geodesic import _components

    rng = np.random.default_rng(seed)
    n = int(rng.integers(5, 300))
    order = rng.permutation(n)
    a, b = [], []
    start = 0
    while start < n:
        size = int(rng.integers(1, 40))
        chain = order[start : start + size]
        a.extend(chain[:-1])
        b.extend(chain[1:])
        if len(chain) > 2 and rng.random() < 0.5:  # closed: a ring
            a.append(chain[-1])
            b.append(chain[0])
        start += size
    a_arr, b_arr = np.asarray(a, dtype=np.int64), np.asarray(b, dtype=np.int64)
    count, labels = _components(n, a_arr, b_arr)
    expected_count, expected = connected_components(
        coo_matrix((np.ones(len(a)), (a_arr, b_arr)), shape=(n, n)), directed=False
    )
    assert count == expected_count > 1
    assert np.array_equal(labels, expected)


def test_mesh_edges_are_each_undirected_edge_once() -> None:
    """Two triangles sharing an edge, a repeated face and a lone triangle: 8 edges, each once,
    lower index first, in order."""
    from stc_service.skeleton.mesh import mesh_edges

    faces = np.array([[0, 1, 2], [2, 1, 3], [0, 1, 2], [7, 5, 6]])
    edges = mesh_edges(faces)
    expected = [[0, 1], [0, 2], [1, 2], [1, 3], [2, 3], [5, 6], [5, 7], [6, 7]]
    assert edges.tolist() == expected
    assert mesh_edges(np.zeros((0, 3), dtype=np.int64)).shape == (0, 2)


def _textbook_persistence(graph: object, values: np.ndarray) -> dict[int, float]:
    """0-dimensional superlevel persistence by adding vertices from the highest down."""
    import scipy.sparse as sp

    adjacency = sp.csr_matrix(graph)
    component: dict[int, int] = {}  # vertex -> the maximum of its component
    deaths: dict[int, float] = {}
    for v in np.argsort(-values, kind="stable").tolist():
        tops = {
            component[u]
            for u in adjacency.indices[adjacency.indptr[v] : adjacency.indptr[v + 1]]
            if u in component
        }
        if not tops:
            component[v] = v
            continue
        elder = max(tops, key=lambda m: values[m])
        for m in tops - {elder}:
            deaths[m] = float(values[m] - values[v])
        for u, m in list(component.items()):
            if m in tops:
                component[u] = elder
        component[v] = elder
    deaths[int(np.argmax(values))] = float(values.max() - values.min())
    return {m: p for m, p in deaths.items() if p > 0}


@pytest.mark.parametrize("noise", [0.05, 1.0])
def test_persistent_maxima_are_the_textbook_pairs(noise: float) -> None:
    """A rough function on a triangulated grid (tens to hundreds of maxima): the same maxima
    and persistences as adding the vertices from the highest down, most persistent first."""
    import scipy.sparse as sp

    rng = np.random.default_rng(3)
    side = 30
    idx = np.arange(side * side).reshape(side, side)
    rows = np.concatenate([idx[:, :-1].ravel(), idx[:-1, :].ravel(), idx[:-1, :-1].ravel()])
    cols = np.concatenate([idx[:, 1:].ravel(), idx[1:, :].ravel(), idx[1:, 1:].ravel()])
    graph = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(side**2, side**2))
    graph = (graph + graph.T).tocsr()
    values = np.sin(np.arange(side**2) / 37.0) + noise * rng.normal(size=side**2)
    maxima, persistence = persistent_maxima(graph, values)
    expected = _textbook_persistence(graph, values)
    assert len(expected) > 10
    assert dict(zip(maxima.tolist(), persistence.tolist(), strict=True)) == pytest.approx(expected)
    assert (np.diff(persistence) <= 0).all()


def test_extremity_labels_never_put_the_head_below_the_feet() -> None:
    # four tips (one hand fused), arms raised: a foot measured widest (a boot, a prop) gives
    # a layout that fits a body (its "feet" a raised hand and the other foot), upside down
    to_trunk = np.array([0.25, 0.7, 1.05, 1.1])  # head, hand, foot, foot
    pairwise = to_trunk[:, None] + to_trunk[None, :] - 2 * np.diag(to_trunk)
    girth = np.array([0.09, 0.03, 0.13, 0.04])
    blind = label_extremities(pairwise, girth)
    assert blind.head == 2 and set(blind.feet) == {1, 3}
    heights = np.array([1.70, 2.10, 0.05, 0.05])  # head, raised hand, foot, foot (+z up)
    lab = label_extremities(pairwise, girth, heights)
    assert lab.head == 0 and lab.hands == (1,) and set(lab.feet) == {2, 3}
    assert HEAD_FROM_UPRIGHT in lab.problems
    # upright as measured: nothing changes, nothing is flagged
    upright = label_extremities(pairwise, np.array([0.13, 0.03, 0.09, 0.04]), heights)
    assert upright.head == 0 and upright.problems == ()


def test_a_body_upside_down_is_rejected_not_read_with_its_arms_as_legs() -> None:
    posed = _posed("default", "arm-stretch", 1.2)  # arms overhead
    upright = segment_body(
        coarsen_mesh(clean_mesh(posed.vertices, posed.faces), 6000),
        SegmentParams(),
        np.array([0.0, 1.0, 0.0]),
    )
    head = upright.limbs[Limb.HEAD]
    assert head is not None
    assert upright.mesh.vertices[head.tip, 2] > posed.joints[Joint.HIP_CENTER, 2] + 0.4
    assert HEAD_FROM_UPRIGHT not in upright.problems
    # turned half round about x (the world's +z now points at its feet): no layout is upright
    flipped = posed.vertices * np.array([1.0, -1.0, -1.0])
    with pytest.raises(MeshRejected, match="upside down"):
        segment_body(
            coarsen_mesh(clean_mesh(flipped, posed.faces), 6000),
            SegmentParams(),
            np.array([0.0, 1.0, 0.0]),
        )
