"""Shared inputs for the export tests: synthetic takes with known joints."""

from __future__ import annotations

import numpy as np

from stc_service.skeleton.joints import N_JOINTS, PARENTS, Joint
from stc_service.skeleton.sequence import SkeletonSequence
from tests.skeleton_synth import Motion, synth_motion

FPS = 30.0


def synthetic_take(
    motion: Motion, n_frames: int, rng: np.random.Generator, first_index: int = 0
) -> SkeletonSequence:
    """A final-stage sequence of a synthetic motion (constant bone lengths), confidences random."""
    joints = synth_motion(n_frames, FPS, motion, rng)
    confidence = rng.uniform(0.5, 1.0, (n_frames, N_JOINTS))
    indices = np.arange(first_index, first_index + n_frames)
    return SkeletonSequence.from_arrays(joints, FPS, "final", confidence, indices)


def with_holes(take: SkeletonSequence, stage: str, *holes: tuple[int, int]) -> SkeletonSequence:
    """``take``'s joints (frames 0, 1, ...) as ``stage``, without those at (frame, joint)
    ``holes``."""
    joints = take.joints.copy()
    for frame, joint in holes:
        joints[frame, joint] = np.nan
    return SkeletonSequence.from_arrays(joints, FPS, stage)


def empty_take() -> SkeletonSequence:
    """A final-stage sequence without frames."""
    return SkeletonSequence.from_arrays(np.zeros((0, N_JOINTS, 3)), FPS, "final")


def bone_vectors(joints: np.ndarray) -> np.ndarray:
    """bones : (T, 20, 3) float, joint - parent (root row: zeros)."""
    bones = joints - joints[:, np.maximum(PARENTS, 0)]
    bones[:, 0] = 0.0
    return bones


BRANCH_BONES = frozenset(
    {Joint.SPINE, Joint.HIP_LEFT, Joint.HIP_RIGHT, Joint.HEAD, Joint.SHOULDER_LEFT,
     Joint.SHOULDER_RIGHT}
)  # fmt: skip
"""The bones leaving hip_center and shoulder_center (glTF animates them as measured)."""


def fixed_length_joints(joints: np.ndarray, measured: frozenset[int] = frozenset()) -> np.ndarray:
    """joints : (T, 20, 3) rebuilt from the root with each bone's median length along its
    measured direction: what a one-length-per-bone skeleton can reproduce. Bones ending at a
    joint in ``measured`` keep their measured vector instead."""
    bones = bone_vectors(joints)
    lengths = np.linalg.norm(bones, axis=2)
    median = np.median(lengths, axis=0)
    out = np.empty_like(joints)
    out[:, 0] = joints[:, 0]
    for j in range(1, N_JOINTS):
        if j in measured:
            out[:, j] = out[:, PARENTS[j]] + bones[:, j]
        else:
            direction = bones[:, j] / lengths[:, j, None]
            out[:, j] = out[:, PARENTS[j]] + median[j] * direction
    return out
