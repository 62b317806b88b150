"""The initial 20-joint skeleton (STC stage 1) against the simulated body's true joints.

Meshes: the posed MakeHuman body (drivers.sim.body + actions), and the same body rebuilt
as a visual hull (tests/hull_meshes.py: voxel carving from orthographic silhouettes,
marching cubes), which webs the crotch and the armpits and fuses arms that touch the
trunk, as a studio hull does.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace

import numpy as np
import pytest

from drivers.sim.actions import make_action
from drivers.sim.body import BODY_SHAPES, BodyModel, PosedBody, load_body_asset
from stc_service.skeleton.initial import (
    FrameSkeleton,
    InitialParams,
    MeshRejected,
    RingPlacement,
    initial_skeleton,
)
from stc_service.skeleton.joints import JOINT_NAMES, LEFT_ARM, LEFT_LEG, MIRROR, N_JOINTS, Joint
from stc_service.skeleton.segment import UNLABELLED, SegmentParams
from tests.hull_meshes import visual_hull


@functools.cache
def _body(shape: str) -> BodyModel:
    return BodyModel(load_body_asset(), BODY_SHAPES[shape])


@functools.cache
def _posed(shape: str, action: str, t: float) -> PosedBody:
    body = _body(shape)
    return body.pose(make_action(action, body).pose_at(t))


# --- scoring ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Scored:
    name: str
    errors: np.ndarray  # (20,) metres, NaN where not found
    skeleton: FrameSkeleton
    truth: np.ndarray


def _score(
    name: str,
    vertices: np.ndarray,
    faces: np.ndarray,
    truth: np.ndarray,
    params: InitialParams | None = None,
) -> Scored:
    sk = initial_skeleton(vertices, faces, params)
    return Scored(name, np.linalg.norm(sk.joints - truth, axis=1), sk, truth)


def _print_table(title: str, results: list[Scored]) -> None:
    errors = np.array([r.errors for r in results]) * 100
    print(
        f"\n{title}: {len(results)} frames, MPJPE {np.nanmean(errors):.2f} cm, "
        f"worst joint {np.nanmax(errors):.1f} cm"
    )
    for j in range(N_JOINTS):
        print(
            f"  {JOINT_NAMES[j]:16s} mean {np.nanmean(errors[:, j]):5.2f}  "
            f"max {np.nanmax(errors[:, j]):5.2f} cm"
        )


def _sides_correct(skeleton: FrameSkeleton, truth: np.ndarray) -> bool:
    """Every found limb joint is nearer its own true joint than the mirrored one."""
    for j in (*LEFT_ARM, *LEFT_LEG):
        for joint in (j, MIRROR[j]):
            p = skeleton.joints[joint]
            if np.isfinite(p).all() and np.linalg.norm(p - truth[joint]) > np.linalg.norm(
                p - truth[MIRROR[joint]]
            ):
                return False
    return True


_CLEAN_FRAMES = [
    (shape, action, t)
    for shape in ("default", "tall-male")
    for action, t in (
        ("arm-stretch", 0.0),  # arms down
        ("arm-stretch", 1.2),  # arms overhead
        ("arm-stretch", 2.1),  # arms out
        ("walk", 1.0),
        ("squat", 1.5),
    )
]


@pytest.fixture(scope="module")
def clean_results() -> list[Scored]:
    out = []
    for shape, action, t in _CLEAN_FRAMES:
        posed = _posed(shape, action, t)
        out.append(_score(f"{shape} {action}@{t}", posed.vertices, posed.faces, posed.joints))
    _print_table("clean posed bodies, rings placement", out)
    return out


def test_clean_bodies_mpjpe_within_2_5_cm(clean_results: list[Scored]) -> None:
    for r in clean_results:
        assert np.nanmean(r.errors) <= 0.025, (r.name, np.round(r.errors * 100, 1))
        assert np.nanmax(r.errors) <= 0.08, (r.name, JOINT_NAMES[int(np.nanargmax(r.errors))])
    assert np.nanmean([r.errors for r in clean_results]) <= 0.022


def test_clean_bodies_all_joints_found_with_correct_sides(clean_results: list[Scored]) -> None:
    for r in clean_results:
        assert np.isfinite(r.skeleton.joints).all(), r.name
        assert (r.skeleton.confidence > 0).all(), r.name
        assert (r.skeleton.confidence <= 1).all()
        assert _sides_correct(r.skeleton, r.truth), r.name
        assert r.skeleton.graph_ok, (r.name, r.skeleton.problems)


def test_labels_cover_every_input_vertex(clean_results: list[Scored]) -> None:
    posed = _posed(*_CLEAN_FRAMES[0])
    labels = clean_results[0].skeleton.labels
    assert labels.shape == (len(posed.vertices),)
    assert (labels != UNLABELLED).all()
    assert set(np.unique(labels).tolist()) == set(range(15))


def test_turned_body_gets_left_and_right_from_its_feet() -> None:
    posed = _posed("default", "walk", 2.0)
    c, s = np.cos(np.radians(135)), np.sin(np.radians(135))
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    r = _score("turned", posed.vertices @ rot.T, posed.faces, posed.joints @ rot.T)
    assert _sides_correct(r.skeleton, r.truth)
    assert np.nanmean(r.errors) <= 0.025


@pytest.mark.parametrize("shape", ["broad", "short-slim"])
def test_bent_knee_sits_where_shin_and_thigh_axes_meet(shape: str) -> None:
    # the squat's bottom (knees at 86 degrees) is in no calibration frame
    posed = _posed(shape, "squat", 1.6)
    straight_only = InitialParams(rings=replace(RingPlacement(), bend_blend=(179.0, 180.0)))
    axes = _score("axes", posed.vertices, posed.faces, posed.joints)
    rings = _score("rings only", posed.vertices, posed.faces, posed.joints, straight_only)
    knees = [Joint.KNEE_LEFT, Joint.KNEE_RIGHT]
    hips = [Joint.HIP_LEFT, Joint.HIP_RIGHT]
    print(f"\n{shape} knees: axes {axes.errors[knees]} m, rings {rings.errors[knees]} m")
    assert axes.errors[knees].max() < 0.02
    assert rings.errors[knees].min() > 0.025  # the ring slid up the thigh
    assert axes.errors[hips].max() < 0.04  # hips hang off the knees


def test_paper_placement_runs_and_rings_measure_better() -> None:
    frames = [_posed("default", "arm-stretch", 2.1), _posed("tall-male", "walk", 1.0)]
    paper = [
        _score("paper", p.vertices, p.faces, p.joints, InitialParams(placement="paper"))
        for p in frames
    ]
    rings = [_score("rings", p.vertices, p.faces, p.joints) for p in frames]
    _print_table("paper placement (patch centroids, CShoulder split, completion)", paper)
    for r in paper:
        assert np.isfinite(r.skeleton.joints).all()
        assert np.nanmean(r.errors) < 0.15
    assert np.nanmean([r.errors for r in rings]) < 0.5 * np.nanmean([r.errors for r in paper])


# --- webbed meshes ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def hull_results() -> list[Scored]:
    out = []
    for shape, action, t in (
        ("default", "arm-stretch", 0.0),
        ("default", "walk", 1.0),
        ("tall-male", "arm-stretch", 2.1),
    ):
        posed = _posed(shape, action, t)
        hv, hf = visual_hull(posed.vertices.astype(np.float64), posed.faces)
        out.append(_score(f"hull {shape} {action}@{t}", hv, hf, posed.joints))
    _print_table("visual hull (1 cm voxels, 49 views), rings placement", out)
    return out


def test_webbed_hull_mpjpe_within_4_cm(hull_results: list[Scored]) -> None:
    for r in hull_results:
        found = np.isfinite(r.errors)
        assert found.sum() >= 16, (r.name, r.skeleton.problems)
        assert np.nanmean(r.errors) <= 0.04, (r.name, np.round(r.errors * 100, 1))
        assert _sides_correct(r.skeleton, r.truth), r.name
    assert np.nanmean([r.errors for r in hull_results]) <= 0.035


def test_hull_webbing_is_reported() -> None:
    posed = _posed("default", "arm-stretch", 0.0)  # arms down, touching the hips
    hv, hf = visual_hull(posed.vertices.astype(np.float64), posed.faces, close_voxels=2)
    r = _score("closed hull", hv, hf, posed.joints)
    print(
        f"\nclosed hull (2-voxel closing): MPJPE {np.nanmean(r.errors) * 100:.2f} cm, "
        f"problems {r.skeleton.problems}"
    )
    assert r.skeleton.problems
    assert not r.skeleton.graph_ok
    assert np.nanmean(r.errors) <= 0.06


# --- rejected and damaged input -----------------------------------------------------------


def _o3d_mesh(kind: str) -> tuple[np.ndarray, np.ndarray]:
    o3d = pytest.importorskip("open3d")
    if kind == "sphere":
        mesh = o3d.geometry.TriangleMesh.create_sphere(0.5, 40)
    elif kind == "box":
        mesh = o3d.geometry.TriangleMesh.create_box(0.5, 0.3, 1.7).subdivide_midpoint(4)
    else:
        mesh = o3d.geometry.TriangleMesh.create_cylinder(0.15, 1.7, 40, 20)
    return np.asarray(mesh.vertices), np.asarray(mesh.triangles)


@pytest.mark.parametrize(
    ("case", "reason"),
    [
        ("empty", "empty"),
        ("nan", "NaN"),
        ("no faces", "no faces"),
        ("sphere", "persistent extremities"),
        ("box", "persistent extremities"),
        ("cylinder", "persistent extremities"),
        ("millimetres", "metres"),
    ],
)
def test_rejects_what_is_not_a_body(case: str, reason: str) -> None:
    posed = _posed("default", "walk", 0.0)
    if case == "empty":
        v, f = np.zeros((0, 3)), np.zeros((0, 3), dtype=int)
    elif case == "nan":
        v, f = posed.vertices.astype(np.float64).copy(), posed.faces
        v[100] = np.nan
    elif case == "no faces":
        v, f = posed.vertices, np.zeros((0, 3), dtype=int)
    elif case == "millimetres":
        v, f = posed.vertices * 1000.0, posed.faces
    else:
        v, f = _o3d_mesh(case)
    with pytest.raises(MeshRejected, match=reason) as info:
        initial_skeleton(v, f)
    assert info.value.reason


def test_copes_with_holes_blobs_noise_and_shuffled_vertices() -> None:
    rng = np.random.default_rng(7)
    posed = _posed("tall-male", "walk", 1.5)
    v = posed.vertices.astype(np.float64) + rng.normal(0.0, 0.002, posed.vertices.shape)
    f = posed.faces[rng.random(len(posed.faces)) > 0.03]  # 3 % of faces gone: holes
    blobs_v, blobs_f = [], []
    for k in range(3):  # small floating blobs (reconstruction debris)
        centre = rng.uniform([-0.8, -0.8, 0.2], [0.8, 0.8, 1.8])
        bv = centre + 0.02 * rng.normal(size=(12, 3))
        blobs_f.append(np.array([[0, 1, 2], [2, 3, 4], [4, 5, 6], [6, 7, 8]]) + len(v) + 12 * k)
        blobs_v.append(bv)
    v = np.concatenate([v, *blobs_v])
    f = np.concatenate([f, *blobs_f])
    order = rng.permutation(len(v))
    inverse = np.argsort(order)
    v, f = v[order], inverse[f]
    r = _score("damaged", v, f, posed.joints)
    print(f"\nholes + blobs + 2 mm noise: MPJPE {np.nanmean(r.errors) * 100:.2f} cm")
    assert np.isfinite(r.skeleton.joints).all()
    assert np.nanmean(r.errors) <= 0.03
    assert _sides_correct(r.skeleton, r.truth)
    blob_vertices = inverse[len(posed.vertices) :]
    assert (r.skeleton.labels[blob_vertices] == UNLABELLED).all()


def test_dense_and_uneven_meshes_are_coarsened_to_the_same_answer() -> None:
    posed = _posed("default", "arm-stretch", 2.1)
    v, f = posed.vertices.astype(np.float64), posed.faces.astype(np.int64)
    # split every face of the upper body in four: uneven sampling, 2x the vertices there
    upper = v[f].mean(axis=1)[:, 2] > 1.0
    e = np.sort(
        np.concatenate([f[upper][:, [0, 1]], f[upper][:, [1, 2]], f[upper][:, [2, 0]]]), axis=1
    )
    edges, inv = np.unique(e, axis=0, return_inverse=True)
    mids = len(v) + np.arange(len(edges))
    v2 = np.concatenate([v, 0.5 * (v[edges[:, 0]] + v[edges[:, 1]])])
    m = inv.reshape(3, -1).T + len(v)
    a, b, c = f[upper].T
    split = np.concatenate(
        [np.c_[a, m[:, 0], m[:, 2]], np.c_[m[:, 0], b, m[:, 1]], np.c_[m[:, 2], m[:, 1], c], m]
    )
    f2 = np.concatenate([f[~upper], split])
    assert len(mids) > 5000
    base = _score("base", v, f, posed.joints)
    uneven = _score("uneven", v2, f2, posed.joints)
    coarse = _score(
        "coarse",
        v2,
        f2,
        posed.joints,
        InitialParams(segment=SegmentParams(max_graph_vertices=6000)),
    )
    print(
        f"\nMPJPE base {np.nanmean(base.errors) * 100:.2f}, "
        f"uneven {np.nanmean(uneven.errors) * 100:.2f}, "
        f"coarsened to 6k {np.nanmean(coarse.errors) * 100:.2f} cm"
    )
    assert np.nanmean(uneven.errors) <= 0.025
    assert np.nanmean(coarse.errors) <= 0.03
    assert coarse.skeleton.labels.shape == (len(v2),)


def test_same_mesh_same_skeleton() -> None:
    posed = _posed("default", "squat", 0.8)
    a = initial_skeleton(posed.vertices, posed.faces)
    b = initial_skeleton(posed.vertices.copy(), posed.faces.copy())
    assert np.array_equal(a.joints, b.joints)
    assert np.array_equal(a.labels, b.labels)


def test_hand_fused_to_the_thigh_leaves_that_arm_out_and_says_so() -> None:
    posed = _posed("default", "arm-stretch", 0.0)  # arms down, hands beside the thighs
    v, f, truth = posed.vertices.astype(np.float64), posed.faces.astype(np.int64), posed.joints
    hand = np.flatnonzero(np.linalg.norm(v - truth[Joint.HAND_LEFT], axis=1) < 0.05)
    knee, hip = truth[Joint.KNEE_LEFT], truth[Joint.HIP_LEFT]
    u = np.clip((v - knee) @ (hip - knee) / np.sum((hip - knee) ** 2), 0, 1)
    on_thigh = np.linalg.norm(v - (knee + u[:, None] * (hip - knee)), axis=1) < 0.12
    thigh = np.flatnonzero(on_thigh & (u > 0.2) & (u < 0.9))
    # bridge triangles from every hand vertex to the thigh vertex nearest it: fused skin
    nearest = thigh[np.argmin(np.linalg.norm(v[hand][:, None] - v[thigh][None], axis=2), axis=1)]
    bridge = np.c_[hand, nearest, np.roll(hand, 1)]
    sk = initial_skeleton(v, np.concatenate([f, bridge]))
    errors = np.linalg.norm(sk.joints - truth, axis=1)
    print(f"\nfused left hand: problems {sk.problems}")
    assert not sk.graph_ok
    assert any("extremities" in p for p in sk.problems)
    assert np.isnan(sk.joints[[Joint.HAND_LEFT, Joint.WRIST_LEFT, Joint.ELBOW_LEFT]]).all()
    assert (sk.confidence[[Joint.HAND_LEFT, Joint.WRIST_LEFT, Joint.ELBOW_LEFT]] == 0).all()
    free = [
        j for j in range(N_JOINTS) if j not in (Joint.HAND_LEFT, Joint.WRIST_LEFT, Joint.ELBOW_LEFT)
    ]
    assert np.isfinite(sk.joints[free]).all()
    assert np.nanmean(errors[free]) <= 0.03
    assert _sides_correct(sk, truth)
