"""Bone-name presets and the rest pose of BVH and glTF, read back with ``bvh`` and
``pygltflib`` and posed by forward kinematics (the helpers of test_export_bvh / _gltf)."""

from __future__ import annotations

import bvh
import numpy as np
import pygltflib
import pytest

from stc_service.export.bvh import WORLD_TO_BVH, bvh_joint_names
from stc_service.export.formats import export_files
from stc_service.export.gltf import WORLD_TO_GLTF
from stc_service.export.naming import PRESETS, bone_names
from stc_service.export.options import NAMING_PRESETS, ExportOptions, NamingPreset
from stc_service.skeleton.joints import JOINT_NAMES, N_JOINTS, PARENTS, Joint
from stc_service.skeleton.sequence import SkeletonSequence
from tests.test_export_bvh import bvh_forward_kinematics
from tests.test_export_gltf import animated_world_positions
from tests.test_export_helpers import FPS, synthetic_take

MIXAMO_CORE = (
    "Hips", "Spine", "Spine1", "Spine2", "Neck", "Head", "LeftShoulder", "LeftArm",
    "LeftForeArm", "LeftHand", "RightShoulder", "RightArm", "RightForeArm", "RightHand",
    "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "RightUpLeg", "RightLeg", "RightFoot",
    "RightToeBase",
)  # fmt: skip
"""The HumanIK / Mixamo bones that auto-mappers require (without the mixamorig: prefix)."""
CMU_CORE = (
    "Hips", "LHipJoint", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "RHipJoint",
    "RightUpLeg", "LowerBack", "Spine", "Spine1", "Neck", "Head", "LeftShoulder", "LeftArm",
    "LeftForeArm", "LeftHand", "RightShoulder", "RightArm", "RightForeArm", "RightHand",
)  # fmt: skip


def _a_pose(drop_degrees: float) -> np.ndarray:
    """joints : (20, 3), a standing figure facing +y with the arms ``drop_degrees`` down."""
    c, s = np.cos(np.radians(drop_degrees)), np.sin(np.radians(drop_degrees))
    pose = np.array(
        [
            [0, 0, 1.0], [0, 0, 1.2], [0, 0, 1.45], [0, 0, 1.62],
            [-0.18, 0, 1.42], [0, 0, 0], [0, 0, 0], [0, 0, 0],
            [0.18, 0, 1.42], [0, 0, 0], [0, 0, 0], [0, 0, 0],
            [-0.09, 0, 0.94], [-0.09, 0, 0.52], [-0.09, 0, 0.1], [-0.09, 0.15, 0.1],
            [0.09, 0, 0.94], [0.09, 0, 0.52], [0.09, 0, 0.1], [0.09, 0.15, 0.1],
        ]
    )  # fmt: skip
    for side, chain in ((-1.0, (4, 5, 6, 7)), (1.0, (8, 9, 10, 11))):
        for parent, child, length in zip(chain[:-1], chain[1:], (0.28, 0.26, 0.08), strict=True):
            pose[child] = pose[parent] + length * np.array([side * c, 0.0, -s])
    return pose


@pytest.mark.parametrize("preset", NAMING_PRESETS)
def test_bvh_names_follow_the_preset_and_forward_kinematics_gives_the_joints(
    preset: NamingPreset,
) -> None:
    take = synthetic_take("jumping_jacks", 30, np.random.default_rng(51))
    names = bone_names(preset)
    for rest_pose in ("t", "a"):
        options = ExportOptions(naming=preset, rest_pose=rest_pose)
        text = export_files(take, "bvh", options).parts[0].data.decode("utf-8")
        doc = bvh.Bvh(text)
        assert doc.get_joints_names() == bvh_joint_names(preset)
        positions, _ = bvh_forward_kinematics(text)
        posed = np.stack([positions[n] for n in names.joints], axis=1) @ WORLD_TO_BVH / 100.0
        error = np.linalg.norm(posed - take.joints, axis=2)
        assert error.max() < 1e-4, (preset, rest_pose, error.max())
    present = {n.removeprefix("mixamorig:") for n in bvh_joint_names(preset)}
    if preset in ("mixamo", "humanik"):
        assert set(MIXAMO_CORE) <= present
    if preset == "mixamo":
        assert all(n.startswith("mixamorig:") for n in bvh_joint_names(preset))
    if preset == "cmu":
        assert set(CMU_CORE) <= present
    assert len(set(bvh_joint_names(preset))) == N_JOINTS + 6


def test_preset_names_sit_where_the_tools_expect_those_joints() -> None:
    names = PRESETS["humanik"]
    for joint, expected in (
        (Joint.SHOULDER_LEFT, "LeftArm"),  # the glenohumeral joint, not the clavicle
        (Joint.ELBOW_LEFT, "LeftForeArm"),
        (Joint.WRIST_RIGHT, "RightHand"),
        (Joint.HIP_RIGHT, "RightUpLeg"),
        (Joint.KNEE_RIGHT, "RightLeg"),
        (Joint.ANKLE_LEFT, "LeftFoot"),
    ):
        assert names.joints[joint] == expected
    assert names.branch(Joint.SHOULDER_LEFT) == "LeftShoulder"  # the clavicle, at the neck
    assert PRESETS["cmu"].branch(Joint.HIP_LEFT) == "LHipJoint"


def test_rest_pose_option_gives_zero_rotations_for_a_take_in_that_pose() -> None:
    def rotations(pose: np.ndarray, rest_pose: str) -> np.ndarray:
        joints = np.tile(pose, (3, 1, 1))
        joints[:, :, 1] += np.arange(3)[:, None] * 0.1
        sequence = SkeletonSequence.from_arrays(joints, FPS, "final")
        options = ExportOptions(rest_pose=rest_pose, naming="humanik")
        doc = bvh.Bvh(export_files(sequence, "bvh", options).parts[0].data.decode())
        return np.array(doc.frames, dtype=float)[:, 3:]

    a_pose = _a_pose(45.0)
    assert np.abs(rotations(a_pose, "a")).max() < 1e-5
    assert np.abs(rotations(a_pose, "t")).max() == pytest.approx(45.0, abs=1e-4)
    assert np.abs(rotations(_a_pose(0.0), "t")).max() < 1e-5


def test_rest_frame_comes_first_in_the_rest_pose() -> None:
    take = synthetic_take("walk_arm_raise", 10, np.random.default_rng(52))
    options = ExportOptions(rest_pose="a", rest_frame=True, naming="cmu")
    text = export_files(take, "bvh", options).parts[0].data.decode()
    doc = bvh.Bvh(text)
    assert doc.nframes == take.n_frames + 1
    values = np.array(doc.frames, dtype=float)
    assert np.abs(values[0, 3:]).max() == 0.0
    positions, _ = bvh_forward_kinematics(text)
    names = bone_names("cmu").joints
    posed = np.stack([positions[n] for n in names], axis=1) @ WORLD_TO_BVH / 100.0
    arm = posed[0, Joint.WRIST_LEFT] - posed[0, Joint.SHOULDER_LEFT]
    assert np.degrees(np.arctan2(-arm[2], -arm[0])) == pytest.approx(45.0, abs=1e-3)
    assert np.linalg.norm(posed[1:] - take.joints, axis=2).max() < 1e-4


@pytest.mark.parametrize("preset", ("mixamo", "cmu"))
def test_gltf_node_names_follow_the_preset_and_the_rest_pose_is_the_one_asked(
    preset: NamingPreset,
) -> None:
    take = synthetic_take("reach_hold", 20, np.random.default_rng(53))
    options = ExportOptions(naming=preset, rest_pose="a")
    gltf = pygltflib.GLTF2.load_from_bytes(export_files(take, "gltf", options).parts[0].data)
    (skin,) = gltf.skins
    assert [gltf.nodes[j].name for j in skin.joints] == list(bone_names(preset).joints)
    _, world = animated_world_positions(gltf)
    posed = world[:, skin.joints] @ WORLD_TO_GLTF
    assert np.linalg.norm(posed - take.joints, axis=2).max() < 1e-4
    rest = np.zeros((N_JOINTS, 3))
    for j in range(N_JOINTS):
        own = np.array(gltf.nodes[j].translation)
        rest[j] = own if j == 0 else rest[PARENTS[j]] + own
    arm = (rest[Joint.WRIST_LEFT] - rest[Joint.SHOULDER_LEFT]) @ WORLD_TO_GLTF
    assert np.degrees(np.arctan2(-arm[2], -arm[0])) == pytest.approx(45.0, abs=1e-3)
    assert JOINT_NAMES[0] != gltf.nodes[0].name
