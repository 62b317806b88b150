"""BVH export: re-read by the independent ``bvh`` parser, posed by our own forward kinematics."""

from __future__ import annotations

import bvh
import numpy as np
import pytest

from stc_service.export.bvh import WORLD_TO_BVH, bvh_bytes, bvh_joint_names
from stc_service.export.checks import ExportError
from stc_service.skeleton.joints import JOINT_NAMES, N_JOINTS, PARENTS, Joint
from stc_service.skeleton.sequence import SkeletonSequence
from tests.skeleton_synth import MOTIONS, Motion
from tests.test_export_helpers import (
    FPS,
    bone_vectors,
    empty_take,
    fixed_length_joints,
    synthetic_take,
    with_holes,
)

_AXES = {"X": 0, "Y": 1, "Z": 2}


def _axis_rotation(axis: str, degrees: np.ndarray) -> np.ndarray:
    """(T, 3, 3) rotations about BVH axis 'X', 'Y' or 'Z'."""
    a = np.radians(degrees)
    c, s = np.cos(a), np.sin(a)
    i, j = [k for k in range(3) if k != _AXES[axis]]
    out = np.tile(np.eye(3), (len(a), 1, 1))
    sign = -1.0 if axis == "Y" else 1.0  # Ry has +sin above the diagonal
    out[:, i, i], out[:, j, j] = c, c
    out[:, i, j], out[:, j, i] = -sign * s, sign * s
    return out


def bvh_forward_kinematics(text: str) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Parse with the ``bvh`` package and pose every joint: ({name: (T, 3)}, {name: (T, 3, 3)})
    in the file's axes and units. Channel semantics: local = product of the channel rotations in
    their listed order; position = parent position + parent rotation @ OFFSET."""
    doc = bvh.Bvh(text)
    values = np.array(doc.frames, dtype=float)
    assert values.shape[0] == doc.nframes
    positions: dict[str, np.ndarray] = {}
    rotations: dict[str, np.ndarray] = {}
    column = 0
    for name in doc.get_joints_names():
        channels = doc.joint_channels(name)
        own = values[:, column : column + len(channels)]
        column += len(channels)
        translation = np.zeros((len(values), 3))
        local = np.tile(np.eye(3), (len(values), 1, 1))
        for channel, v in zip(channels, own.T, strict=True):
            if channel.endswith("position"):
                translation[:, _AXES[channel[0]]] = v
            else:
                local = local @ _axis_rotation(channel[0], v)
        offset = np.array(doc.joint_offset(name))
        parent = doc.joint_parent(name)
        if parent is None:
            positions[name] = offset + translation
            rotations[name] = local
        else:
            positions[name] = positions[parent.name] + rotations[parent.name] @ offset
            rotations[name] = rotations[parent.name] @ local
    assert column == values.shape[1]
    return positions, rotations


def _to_world(positions: dict[str, np.ndarray], scale: float) -> np.ndarray:
    """joints : (T, 20, 3) world metres from BVH positions."""
    return np.stack([positions[n] for n in JOINT_NAMES], axis=1) @ WORLD_TO_BVH / scale


@pytest.mark.parametrize("motion", MOTIONS)
def test_bvh_round_trip_reproduces_the_joints(motion: Motion) -> None:
    take = synthetic_take(motion, 40, np.random.default_rng(7))
    positions, _ = bvh_forward_kinematics(bvh_bytes(take).decode("utf-8"))
    error = np.linalg.norm(_to_world(positions, 100.0) - take.joints, axis=2)
    print(f"{motion}: BVH round trip max {error.max() * 1e6:.2f} um")
    assert error.max() < 0.01
    assert error.max() < 1e-4  # in practice limited by the 6-decimal text only


def test_bvh_hierarchy_has_one_length_per_bone_and_branch_helpers() -> None:
    take = synthetic_take("walk_arm_raise", 20, np.random.default_rng(1))
    doc = bvh.Bvh(bvh_bytes(take).decode("utf-8"))
    names = doc.get_joints_names()
    assert names == bvh_joint_names()
    assert set(JOINT_NAMES) <= set(names) and len(names) == N_JOINTS + 6
    true_lengths = np.linalg.norm(bone_vectors(take.joints)[0], axis=1)
    for j in range(1, N_JOINTS):
        parent = doc.joint_parent(JOINT_NAMES[j]).name
        if parent.endswith("_branch"):
            assert np.allclose(doc.joint_offset(parent), 0.0)
            parent = doc.joint_parent(parent).name
        assert parent == JOINT_NAMES[PARENTS[j]]
        length_cm = np.linalg.norm(doc.joint_offset(JOINT_NAMES[j]))
        assert abs(length_cm / 100 - true_lengths[j]) < 1e-6
    assert doc.frame_time == pytest.approx(1 / FPS, rel=1e-8)
    assert doc.nframes == 20


def test_bvh_axes_are_y_up_facing_plus_z() -> None:
    take = synthetic_take("reach_hold", 5, np.random.default_rng(2))
    positions, _ = bvh_forward_kinematics(bvh_bytes(take, units="m").decode("utf-8"))
    head_y = positions["head"][:, 1]
    foot_y = positions["foot_left"][:, 1]
    assert (head_y - foot_y > 1.4).all()  # metres, up is +Y
    ahead = positions["foot_left"][:, 2] - positions["ankle_left"][:, 2]
    assert (ahead > 0.1).all()  # toes point +Z
    assert (positions["shoulder_left"][:, 0] > positions["shoulder_right"][:, 0]).all()


def test_bvh_of_noisy_joints_keeps_lengths_fixed_and_directions_measured() -> None:
    rng = np.random.default_rng(3)
    take = synthetic_take("jumping_jacks", 30, rng)
    noisy_joints = take.joints + rng.normal(0.0, 0.005, take.joints.shape)
    noisy = SkeletonSequence.from_arrays(noisy_joints, FPS, "final")
    positions, _ = bvh_forward_kinematics(bvh_bytes(noisy).decode("utf-8"))
    posed = _to_world(positions, 100.0)
    lengths = np.linalg.norm(bone_vectors(posed), axis=2)[:, 1:]
    assert lengths.std(axis=0).max() < 1e-6
    expected = fixed_length_joints(noisy_joints)
    error = np.linalg.norm(posed - expected, axis=2)
    raw = np.linalg.norm(posed - noisy_joints, axis=2)
    print(
        f"noisy input: vs fixed-length {error.max() * 1e6:.2f} um, vs raw mean "
        f"{raw.mean() * 1000:.2f} mm max {raw.max() * 1000:.2f} mm"
    )
    assert error.max() < 1e-4


def test_a_t_pose_take_exports_zero_rotations_below_the_body_frames() -> None:
    # rows in joint-table order: arms out sideways, legs straight, feet forward, facing +y
    t_pose = np.array(
        [
            [0, 0, 1.0], [0, 0, 1.2], [0, 0, 1.45], [0, 0, 1.62],
            [-0.18, 0, 1.42], [-0.46, 0, 1.42], [-0.72, 0, 1.42], [-0.8, 0, 1.42],
            [0.18, 0, 1.42], [0.46, 0, 1.42], [0.72, 0, 1.42], [0.8, 0, 1.42],
            [-0.09, 0, 0.94], [-0.09, 0, 0.52], [-0.09, 0, 0.1], [-0.09, 0.15, 0.1],
            [0.09, 0, 0.94], [0.09, 0, 0.52], [0.09, 0, 0.1], [0.09, 0.15, 0.1],
        ]
    )  # fmt: skip
    joints = np.tile(t_pose, (3, 1, 1))
    joints[:, :, 1] += np.arange(3)[:, None] * 0.1  # walking forward, rotations unchanged
    doc = bvh.Bvh(bvh_bytes(SkeletonSequence.from_arrays(joints, FPS, "final")).decode())
    values = np.array(doc.frames, dtype=float)
    assert np.abs(values[:, 3:]).max() < 1e-5  # every rotation channel, root included
    assert np.allclose(values[:, 2], np.array([0.0, 10.0, 20.0]))  # BVH Z = world y, cm


def test_bvh_twist_is_continuous_along_a_take() -> None:
    take = synthetic_take("jumping_jacks", 60, np.random.default_rng(4))
    _, rotations = bvh_forward_kinematics(bvh_bytes(take).decode("utf-8"))
    worst = 0.0
    for name in JOINT_NAMES:
        r = rotations[name]
        step = np.einsum("tji,tjk->tik", r[:-1], r[1:])
        angle = np.degrees(np.arccos(np.clip((np.trace(step, axis1=1, axis2=2) - 1) / 2, -1, 1)))
        worst = max(worst, float(angle.max()))
    print(f"largest frame-to-frame joint turn: {worst:.2f} deg")
    assert worst < 30.0  # a twist flip would be ~180 degrees


def test_bvh_refuses_what_it_cannot_hold() -> None:
    take = synthetic_take("walk_arm_raise", 6, np.random.default_rng(5))
    with pytest.raises(ExportError, match="--gaps fill"):
        bvh_bytes(with_holes(take, "initial", (2, Joint.WRIST_LEFT)))
    with pytest.raises(ExportError, match="no frames"):
        bvh_bytes(empty_take())
    gap = SkeletonSequence.from_arrays(take.joints, FPS, "final", frame_indices=np.r_[0:3, 5:8])
    with pytest.raises(ExportError, match="3..4 are missing"):
        bvh_bytes(gap)
