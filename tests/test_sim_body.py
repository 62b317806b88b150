"""The simulated body: packaged asset, shapes, forward kinematics and linear blend skinning."""

from __future__ import annotations

import importlib.resources
import importlib.util
import math
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from drivers.sim.body import (
    BODY_SHAPES,
    GT_JOINT_NAMES,
    BodyModel,
    BodyShape,
    Pose,
    load_body_asset,
)
from drivers.sim.motion import axis_angle
from drivers.sim.texture import Material

ROOT = Path(__file__).resolve().parents[1]
MAKEHUMAN = ROOT.parent / "shared" / "data" / "makehuman"
needs_makehuman = pytest.mark.skipif(
    not (MAKEHUMAN / "base.obj").is_file(),
    reason=f"raw MakeHuman data not found at {MAKEHUMAN} (CI keeps ../shared beside the clone)",
)


@pytest.fixture(scope="module")
def body() -> BodyModel:
    return BodyModel(load_body_asset())


def _joint(name: str) -> int:
    return GT_JOINT_NAMES.index(name)


def _subtree(body: BodyModel, bone: int) -> np.ndarray:
    """Mask (B,) of a bone and all its descendants."""
    inside = np.zeros(body.n_bones, dtype=bool)
    inside[bone] = True
    for child, parent in enumerate(body.parents):
        if parent >= 0 and inside[parent]:
            inside[child] = True
    return inside


def test_packaged_asset_is_compact_and_consistent() -> None:
    resource = importlib.resources.files("drivers.sim") / "assets" / "makehuman_body.npz"
    with importlib.resources.as_file(resource) as path:
        assert path.stat().st_size < 1.5e6
    asset = load_body_asset()
    assert asset.vertices.shape == (13380, 3) and asset.vertices.dtype == np.float32
    assert asset.faces.shape == (26756, 3) and asset.faces.dtype == np.int32
    assert asset.faces.min() == 0 and asset.faces.max() == 13379
    assert asset.n_bones == 163 and asset.bone_names[0] == "root"
    assert all(p < b for b, p in enumerate(asset.bone_parents))
    np.testing.assert_allclose(asset.weights.sum(axis=1), 1.0, atol=1e-12)
    assert set(np.unique(asset.material)) == {0, 1, 2, 3, 4}
    low, high = asset.vertices.min(axis=0), asset.vertices.max(axis=0)
    assert low[2] == 0.0 and 1.6 < high[2] < 1.7
    np.testing.assert_allclose((low[:2] + high[:2]) / 2, 0.0, atol=1e-6)


def test_mesh_is_closed_and_outward(body: BodyModel) -> None:
    faces = body.faces.astype(np.int64)
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    keys = edges[:, 0] * 100_000 + edges[:, 1]
    reverse = edges[:, 1] * 100_000 + edges[:, 0]
    assert len(np.unique(keys)) == len(keys), "a directed edge appears twice: inconsistent winding"
    assert np.isin(reverse, keys).all(), "an edge has no opposite: the surface has a hole"
    v = body.rest_vertices[faces]
    volume = np.einsum("fi,fi->f", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6.0
    assert 0.045 < volume < 0.07  # m^3, positive = normals outward


def test_ground_truth_names_match_the_skeleton_table() -> None:
    from stc_service.skeleton.joints import JOINT_NAMES

    assert GT_JOINT_NAMES == JOINT_NAMES


def test_rest_pose_faces_plus_y_with_left_at_minus_x(body: BodyModel) -> None:
    joints = body.rest_joints
    for part in ("shoulder", "elbow", "wrist", "hand", "hip", "knee", "ankle", "foot"):
        assert joints[_joint(f"{part}_left"), 0] < -0.05
        assert joints[_joint(f"{part}_right"), 0] > 0.05
    # feet and face point +y: the ball of the foot is ahead of the ankle, the nose ahead of the head
    assert joints[_joint("foot_left"), 1] > joints[_joint("ankle_left"), 1] + 0.1
    face = body.rest_vertices[body.rest_vertices[:, 2] > 1.45]
    assert face[:, 1].max() > joints[_joint("head"), 1] + 0.1
    # vertical order along the body
    heights = [joints[_joint(n), 2] for n in ("ankle_left", "knee_left", "hip_left", "spine")]
    assert heights == sorted(heights)
    assert joints[_joint("shoulder_center"), 2] < joints[_joint("head"), 2] < body.height_m


def test_identity_pose_reproduces_the_rest_mesh_exactly(body: BodyModel) -> None:
    posed = body.pose(body.identity_pose())
    assert posed.vertices.dtype == np.float32 and posed.faces.dtype == np.int32
    assert np.array_equal(posed.vertices, load_body_asset().vertices)
    assert np.array_equal(posed.texcoords, posed.vertices)
    np.testing.assert_allclose(posed.joints, body.rest_joints, atol=1e-12)
    np.testing.assert_allclose(posed.bone_heads, body.rest_heads, atol=1e-12)


def test_root_translation_moves_the_body_rigidly(body: BodyModel) -> None:
    shift = np.array([0.3, -0.2, 0.05])
    posed = body.pose(Pose(shift, body.identity_pose().rotations))
    np.testing.assert_allclose(posed.vertices, body.rest_vertices + shift, atol=1e-6)
    np.testing.assert_allclose(posed.joints, body.rest_joints + shift, atol=1e-12)


def test_ninety_degree_elbow_moves_the_forearm_only(body: BodyModel) -> None:
    rest = body.rest_joints
    elbow, wrist, hand = (rest[_joint(n)] for n in ("elbow_left", "wrist_left", "hand_left"))
    upper = elbow - rest[_joint("shoulder_left")]
    forearm = wrist - elbow
    hinge = np.cross(upper, forearm)  # perpendicular to the forearm
    rotation = axis_angle(hinge, math.pi / 2)
    bone = body.bone_index("lowerarm01.L")
    rotations = body.identity_pose().rotations
    rotations[bone] = rotation
    posed = body.pose(Pose(np.zeros(3), rotations))

    moved = np.linalg.norm(posed.joints[_joint("wrist_left")] - wrist)
    assert moved == pytest.approx(math.sqrt(2) * np.linalg.norm(forearm), abs=1e-9)
    np.testing.assert_allclose(posed.joints[_joint("wrist_left")], elbow + rotation @ forearm)
    np.testing.assert_allclose(posed.joints[_joint("hand_left")], elbow + rotation @ (hand - elbow))
    for name in GT_JOINT_NAMES:
        if name not in ("wrist_left", "hand_left"):
            np.testing.assert_allclose(posed.joints[_joint(name)], rest[_joint(name)], atol=1e-12)

    forearm_bones = _subtree(body, bone)
    weight_on_forearm = (body.asset.weights * forearm_bones[body.asset.weight_bones]).sum(axis=1)
    still = weight_on_forearm == 0.0
    rigid = weight_on_forearm > 1.0 - 1e-9
    assert still.sum() > 10_000 and rigid.sum() > 500
    np.testing.assert_allclose(posed.vertices[still], body.rest_vertices[still], atol=1e-6)
    expected = (body.rest_vertices[rigid] - elbow) @ rotation.T + elbow
    np.testing.assert_allclose(posed.vertices[rigid], expected, atol=1e-6)


def test_skinning_is_batched_like_single_poses(body: BodyModel) -> None:
    rng = np.random.default_rng(7)
    rotations = np.broadcast_to(np.eye(3), (3, body.n_bones, 3, 3)).copy()
    for bone in ("upperleg01.R", "spine03", "upperarm01.L"):
        rotations[:, body.bone_index(bone)] = axis_angle(rng.normal(size=(3, 3)), 0.6)
    roots = rng.normal(scale=0.1, size=(3, 3))
    global_rotations, heads = body.forward_kinematics(rotations, roots)
    batched = body.skin_points(global_rotations, heads)
    for frame in range(3):
        single = body.pose(Pose(roots[frame], rotations[frame]))
        np.testing.assert_allclose(batched[frame], single.vertices, atol=1e-6)
        np.testing.assert_allclose(body.joints_of(global_rotations, heads)[frame], single.joints)


@pytest.mark.parametrize("name", sorted(BODY_SHAPES))
def test_shape_presets_have_the_height_asked(name: str) -> None:
    shape = BODY_SHAPES[name]
    body = BodyModel(load_body_asset(), shape)
    if shape.height_m is not None:
        assert body.height_m == pytest.approx(shape.height_m, abs=1e-9)
    assert body.rest_vertices[:, 2].min() == pytest.approx(0.0, abs=1e-9)
    assert np.isfinite(body.rest_vertices).all()
    # the joints stay inside the reshaped body's extent, in the same order
    low, high = body.rest_vertices.min(axis=0), body.rest_vertices.max(axis=0)
    assert (body.rest_joints > low).all() and (body.rest_joints < high).all()
    assert len(body.sole_vertex_indices()) > 100
    assert (body.material[body.sole_vertex_indices()] == Material.SHOES).all()


def test_shape_parameters_change_the_body() -> None:
    asset = load_body_asset()
    default = BodyModel(asset)
    male = BodyModel(asset, BodyShape(target_weight=1.0))
    broad = BodyModel(asset, BodyShape(girth=1.2))
    assert male.height_m > default.height_m + 0.05  # the target is a taller body
    assert male.leg_length_m() > default.leg_length_m()

    def waist(body: BodyModel) -> np.ndarray:
        """Width and depth (2,) of the clothed trunk at 1 m (the bare forearms excluded)."""
        band = (np.abs(body.rest_vertices[:, 2] - 1.0) < 0.02) & (body.material != 0)
        return np.ptp(body.rest_vertices[band, :2], axis=0)

    np.testing.assert_allclose(waist(broad) / waist(default), 1.2, rtol=0.08)
    np.testing.assert_allclose(broad.rest_joints, default.rest_joints, atol=0.02)
    with pytest.raises(ValueError, match="height_m"):
        BodyShape(height_m=3.0)
    with pytest.raises(ValueError, match="girth"):
        BodyShape(girth=0.1)


def test_every_packaged_shape_target_reshapes_the_body() -> None:
    asset = load_body_asset()
    assert len(asset.shape_target_names) == 12
    assert asset.shape_target_deltas.shape == (12, 13380, 3)
    default = BodyModel(asset)
    for name in asset.shape_target_names:
        shaped = BodyModel(asset, BodyShape(targets=((name, 1.0),)))
        moved = np.linalg.norm(shaped.rest_vertices - default.rest_vertices, axis=1)
        assert moved.max() > 0.01, name
        low, high = shaped.rest_vertices.min(axis=0), shaped.rest_vertices.max(axis=0)
        assert (shaped.rest_joints > low).all() and (shaped.rest_joints < high).all(), name
    # the packed caucasian-male-young target is the legacy one, to its 0.1 mm packing step
    legacy = BodyModel(asset, BodyShape(target_weight=1.0))
    packed = BodyModel(asset, BodyShape(targets=(("caucasian-male-young", 1.0),)))
    np.testing.assert_allclose(packed.rest_vertices, legacy.rest_vertices, atol=1e-4)
    np.testing.assert_allclose(packed.rest_joints, legacy.rest_joints, atol=1e-6)
    with pytest.raises(ValueError, match="no shape target 'elf'.*african-female-young"):
        BodyModel(asset, BodyShape(targets=(("elf", 1.0),)))
    with pytest.raises(ValueError, match="weight of target"):
        BodyShape(targets=(("african-male-old", 1.5),))


def test_pose_rejects_wrong_shapes(body: BodyModel) -> None:
    with pytest.raises(ValueError, match="rotations"):
        Pose(np.zeros(3), np.eye(3))
    with pytest.raises(ValueError, match="bone rotations"):
        body.pose(Pose.identity(5))


def _load_build_script() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "build_body_asset", ROOT / "scripts" / "build_body_asset.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while being defined
    spec.loader.exec_module(module)
    return module


@needs_makehuman
def test_build_script_reproduces_the_packaged_asset(tmp_path: Path) -> None:
    script = _load_build_script()
    first, second = tmp_path / "a.npz", tmp_path / "b.npz"
    assert script.main(["--shared", str(MAKEHUMAN), "-o", str(first)]) == 0
    assert script.main(["--shared", str(MAKEHUMAN), "-o", str(second)]) == 0
    assert first.read_bytes() == second.read_bytes()
    resource = importlib.resources.files("drivers.sim") / "assets" / "makehuman_body.npz"
    with (
        resource.open("rb") as packaged_file,
        np.load(packaged_file) as packaged,
        np.load(first) as built,
    ):
        assert sorted(packaged.files) == sorted(built.files)
        for name in built.files:
            if np.issubdtype(built[name].dtype, np.floating):
                np.testing.assert_allclose(
                    packaged[name], built[name], rtol=0, atol=1e-6, err_msg=name
                )
            else:
                assert np.array_equal(packaged[name], built[name]), name


@needs_makehuman
def test_shaped_joints_are_the_means_of_the_shaped_vertices() -> None:
    """MakeHuman's joint rule (mean of listed full-mesh vertices) holds for a shaped body."""
    script = _load_build_script()
    raw = script.read_makehuman(MAKEHUMAN)
    shaped = raw.vertices.copy()
    shaped[raw.target_indices] += 0.7 * raw.target_deltas
    bones = raw.skeleton["bones"]
    joints = raw.skeleton["joints"]
    body = BodyModel(load_body_asset(), BodyShape(target_weight=0.7))
    names = ("upperleg01.L", "lowerleg01.L", "foot.L", "upperarm01.R", "wrist.R", "head")
    heads_mh = np.array([shaped[joints[bones[n]["head"]]].mean(axis=0) for n in names])
    heads_world = heads_mh @ (script.MAKEHUMAN_TO_WORLD * script.DECIMETRE).T
    ours = np.array([body.rest_heads[body.bone_index(n)] for n in names])
    # equal up to the translation that re-grounds and re-centres the shaped body
    np.testing.assert_allclose(ours - ours[0], heads_world - heads_world[0], atol=1e-9)
