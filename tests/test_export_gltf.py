"""glTF export: loaded with pygltflib, its animated nodes posed by our own node-tree evaluation."""

from __future__ import annotations

import numpy as np
import pygltflib
import pytest
from scipy.spatial.transform import Rotation

from stc_service.export.checks import ExportError
from stc_service.export.gltf import WORLD_TO_GLTF, glb_bytes
from stc_service.skeleton.joints import JOINT_NAMES, N_JOINTS, PARENTS, Joint
from stc_service.skeleton.sequence import SkeletonSequence
from tests.skeleton_synth import MOTIONS, Motion
from tests.test_export_helpers import (
    BRANCH_BONES,
    FPS,
    bone_vectors,
    empty_take,
    fixed_length_joints,
    synthetic_take,
    with_holes,
)

_WIDTH = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def _accessor(gltf: pygltflib.GLTF2, index: int) -> np.ndarray:
    """(count, width) float32 values of a FLOAT accessor."""
    accessor = gltf.accessors[index]
    assert accessor.componentType == pygltflib.FLOAT
    view = gltf.bufferViews[accessor.bufferView]
    start = (view.byteOffset or 0) + (accessor.byteOffset or 0)
    width = _WIDTH[accessor.type]
    raw = gltf.binary_blob()[start : start + accessor.count * width * 4]
    return np.frombuffer(raw, dtype="<f4").reshape(accessor.count, width)


def animated_world_positions(gltf: pygltflib.GLTF2) -> tuple[np.ndarray, np.ndarray]:
    """(times (T,), world positions (T, n_nodes, 3)) of every node at every keyframe, glTF axes.

    A node's local transform is T(translation) R(rotation); animated paths replace the node's
    own values; world = parent world @ local.
    """
    (animation,) = gltf.animations
    times = _accessor(gltf, animation.samplers[0].input)[:, 0]
    n_frames, n_nodes = len(times), len(gltf.nodes)
    translation = np.array([n.translation or [0.0, 0.0, 0.0] for n in gltf.nodes], float)
    rotation = np.array([n.rotation or [0.0, 0.0, 0.0, 1.0] for n in gltf.nodes], float)
    translation = np.tile(translation, (n_frames, 1, 1))
    rotation = np.tile(rotation, (n_frames, 1, 1))
    for channel in animation.channels:
        sampler = animation.samplers[channel.sampler]
        assert sampler.interpolation == "LINEAR"
        assert np.array_equal(_accessor(gltf, sampler.input)[:, 0], times)
        values = _accessor(gltf, sampler.output)
        target = translation if channel.target.path == "translation" else rotation
        target[:, channel.target.node] = values
    parent = {child: i for i, node in enumerate(gltf.nodes) for child in node.children or []}
    world_r = np.zeros((n_frames, n_nodes, 3, 3))
    world_t = np.zeros((n_frames, n_nodes, 3))
    done: set[int] = set()

    def pose(i: int) -> None:
        local_r = Rotation.from_quat(rotation[:, i]).as_matrix()
        if i in parent:
            p = parent[i]
            if p not in done:
                pose(p)
            world_t[:, i] = world_t[:, p] + np.einsum(
                "tij,tj->ti", world_r[:, p], translation[:, i]
            )
            world_r[:, i] = world_r[:, p] @ local_r
        else:
            world_t[:, i], world_r[:, i] = translation[:, i], local_r
        done.add(i)

    for i in range(n_nodes):
        if i not in done:
            pose(i)
    return times, world_t


@pytest.mark.parametrize("motion", MOTIONS)
def test_gltf_loads_with_the_skin_and_animation_and_reproduces_the_joints(motion: Motion) -> None:
    take = synthetic_take(motion, 36, np.random.default_rng(11), first_index=5)
    gltf = pygltflib.GLTF2.load_from_bytes(glb_bytes(take))
    assert gltf.asset.version == "2.0"
    (skin,) = gltf.skins
    assert len(skin.joints) == N_JOINTS
    assert [gltf.nodes[j].name for j in skin.joints] == list(JOINT_NAMES)
    for j in range(1, N_JOINTS):
        assert skin.joints[j] in gltf.nodes[skin.joints[PARENTS[j]]].children
    times, world = animated_world_positions(gltf)
    assert len(times) == take.n_frames
    assert times[0] == pytest.approx(5 / FPS) and times[-1] == pytest.approx(40 / FPS)
    joints = world[:, skin.joints] @ WORLD_TO_GLTF
    error = np.linalg.norm(joints - take.joints, axis=2)
    print(f"{motion}: glTF keyframes max {error.max() * 1e6:.2f} um")
    assert error.max() < 0.01
    assert error.max() < 1e-4  # float32 only


def test_gltf_inverse_bind_matrices_undo_the_rest_pose_on_the_floor() -> None:
    take = synthetic_take("reach_hold", 10, np.random.default_rng(12))
    gltf = pygltflib.GLTF2.load_from_bytes(glb_bytes(take))
    (skin,) = gltf.skins
    inverse_bind = _accessor(gltf, skin.inverseBindMatrices).reshape(N_JOINTS, 4, 4)
    inverse_bind = np.transpose(inverse_bind, (0, 2, 1))  # stored column-major
    rest = np.zeros((N_JOINTS, 3))
    for j in range(N_JOINTS):
        own = np.array(gltf.nodes[j].translation)
        rest[j] = own if j == 0 else rest[PARENTS[j]] + own
        assert gltf.nodes[j].rotation in (None, [0.0, 0.0, 0.0, 1.0])
    rest_matrices = np.tile(np.eye(4), (N_JOINTS, 1, 1))
    rest_matrices[:, :3, 3] = rest
    assert np.abs(inverse_bind @ rest_matrices - np.eye(4)).max() < 1e-6
    feet = rest[[Joint.FOOT_LEFT, Joint.FOOT_RIGHT, Joint.ANKLE_LEFT, Joint.ANKLE_RIGHT], 1]
    assert 0.0 < feet.min() < 0.12  # glTF +Y up: the rest pose stands on the floor
    assert rest[Joint.HEAD, 1] > 1.5


def test_gltf_of_noisy_joints_keeps_limb_lengths_fixed_and_branches_measured() -> None:
    rng = np.random.default_rng(13)
    take = synthetic_take("walk_arm_raise", 24, rng)
    noisy_joints = take.joints + rng.normal(0.0, 0.005, take.joints.shape)
    gltf = pygltflib.GLTF2.load_from_bytes(
        glb_bytes(SkeletonSequence.from_arrays(noisy_joints, FPS, "final"))
    )
    _, world = animated_world_positions(gltf)
    posed = world[:, :N_JOINTS] @ WORLD_TO_GLTF
    lengths = np.linalg.norm(bone_vectors(posed), axis=2)
    chain = [j for j in range(1, N_JOINTS) if j not in BRANCH_BONES]
    assert lengths[:, chain].std(axis=0).max() < 1e-5
    expected = fixed_length_joints(noisy_joints, measured=BRANCH_BONES)
    assert np.linalg.norm(posed - expected, axis=2).max() < 1e-4


def test_gltf_refuses_missing_joints_and_empty_takes() -> None:
    take = synthetic_take("walk_arm_raise", 4, np.random.default_rng(14))
    with pytest.raises(ExportError, match="head"):
        glb_bytes(with_holes(take, "aligned", (1, Joint.HEAD)))
    with pytest.raises(ExportError, match="no frames"):
        glb_bytes(empty_take())
