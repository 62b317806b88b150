"""Exports of the simulated MakeHuman actor's true joints, whose bone lengths are not constant
(the shoulder girdle and spine bend); the BVH is re-read by a second parser, the simulator's."""

from __future__ import annotations

import numpy as np
import pygltflib
import pytest

from drivers.sim.actions import make_action
from drivers.sim.body import BodyModel, load_body_asset
from drivers.sim.bvh import parse_bvh_text
from stc_service.export.bvh import WORLD_TO_BVH, bvh_bytes
from stc_service.export.gltf import WORLD_TO_GLTF, glb_bytes
from stc_service.skeleton.joints import JOINT_NAMES
from stc_service.skeleton.sequence import SkeletonSequence
from tests.test_export_gltf import animated_world_positions
from tests.test_export_helpers import FPS, bone_vectors, fixed_length_joints


def _actor_take(action: str, n_frames: int) -> SkeletonSequence:
    body = BodyModel(load_body_asset())
    motion = make_action(action, body)
    roots, rotations = motion.sample(np.arange(n_frames) / FPS)
    joints = body.joints_of(*body.forward_kinematics(rotations, roots))
    return SkeletonSequence.from_arrays(joints, FPS, "truth")


def _clip_positions(text: str) -> np.ndarray:
    """joints : (T, 20, 3) world metres, posed from drivers.sim.bvh's parse of a cm BVH."""
    clip = parse_bvh_text(text, source="export")
    n_frames, n = clip.n_frames, len(clip.joint_names)
    rotations = np.empty((n_frames, n, 3, 3))
    positions = np.empty((n_frames, n, 3))
    for j, parent in enumerate(clip.parents):
        local_r, local_t = clip.local_rotations[:, j], clip.local_translations[:, j]
        if parent < 0:
            rotations[:, j], positions[:, j] = local_r, local_t
        else:
            rotations[:, j] = rotations[:, parent] @ local_r
            positions[:, j] = positions[:, parent] + np.einsum(
                "tij,tj->ti", rotations[:, parent], local_t
            )
    chosen = [clip.joint_index(name) for name in JOINT_NAMES]
    return positions[:, chosen] @ WORLD_TO_BVH / 100.0


@pytest.mark.parametrize("action", ["arm-stretch", "squat"])
def test_actor_take_round_trips_through_bvh_and_gltf(action: str) -> None:
    take = _actor_take(action, 60)
    lengths = np.linalg.norm(bone_vectors(take.joints)[:, 1:], axis=2)
    assert lengths.std(axis=0).max() > 1e-3  # the truth really has varying lengths

    from_bvh = _clip_positions(bvh_bytes(take).decode("utf-8"))
    bvh_vs_fixed = np.linalg.norm(from_bvh - fixed_length_joints(take.joints), axis=2)
    bvh_vs_truth = np.linalg.norm(from_bvh - take.joints, axis=2)
    assert bvh_vs_fixed.max() < 1e-4
    assert bvh_vs_truth.mean() < 0.003

    gltf = pygltflib.GLTF2.load_from_bytes(glb_bytes(take))
    _, world = animated_world_positions(gltf)
    from_gltf = world[:, : len(JOINT_NAMES)] @ WORLD_TO_GLTF
    gltf_vs_truth = np.linalg.norm(from_gltf - take.joints, axis=2)
    print(
        f"{action}: BVH vs truth mean {bvh_vs_truth.mean() * 1000:.2f} mm, max "
        f"{bvh_vs_truth.max() * 1000:.2f} mm; glTF vs truth max {gltf_vs_truth.max() * 1000:.3f} mm"
    )
    assert gltf_vs_truth.max() < 0.01
