"""Synthetic 20-joint ground truth for the skeleton tests and benchmarks (no body model needed).

A kinematic stick figure with fixed bone lengths (standing height about 1.7 m, facing +y at the
start, subject's left = -x) is posed by forward kinematics from smooth or piecewise-linear joint
angles, sampled at a given fps. ``corrupt`` then adds what a per-frame skeleton extractor gets
wrong: per-axis Gaussian noise, left/right limb swaps, missing frames and garbage frames. Every
random choice goes through a ``numpy.random.Generator`` argument.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from stc_service.skeleton.joints import (
    LEFT_ARM,
    LEFT_LEG,
    N_JOINTS,
    PARENTS,
    RIGHT_ARM,
    RIGHT_LEG,
    Joint,
)

Motion = Literal["walk_arm_raise", "jumping_jacks", "reach_hold"]
MOTIONS: tuple[Motion, ...] = ("walk_arm_raise", "jumping_jacks", "reach_hold")

_TRUNK = [
    [0.0, 0.0, 0.98],  # hip_center
    [0.0, 0.0, 1.18],  # spine
    [0.0, 0.0, 1.45],  # shoulder_center
    [0.0, 0.01, 1.62],  # head
]
_LEFT_ARM = np.array(
    [
        [-0.18, 0.0, 1.42],  # shoulder_left
        [-0.20, 0.0, 1.14],  # elbow_left
        [-0.21, 0.0, 0.88],  # wrist_left
        [-0.21, 0.01, 0.80],  # hand_left
    ]
)
_LEFT_LEG = np.array(
    [
        [-0.09, 0.0, 0.92],  # hip_left
        [-0.09, 0.0, 0.50],  # knee_left
        [-0.09, -0.02, 0.08],  # ankle_left
        [-0.09, 0.13, 0.02],  # foot_left
    ]
)
_MIRROR_X = np.array([-1.0, 1.0, 1.0])
REST_POSE = np.concatenate(
    [_TRUNK, _LEFT_ARM, _LEFT_ARM * _MIRROR_X, _LEFT_LEG, _LEFT_LEG * _MIRROR_X]
)
"""rest_pose : (20, 3) float, metres, standing with arms hanging, facing +y (the right side
the mirror image of the left)."""


def _rotation(axis: str, angle: np.ndarray) -> np.ndarray:
    """rotations : (T, 3, 3) about world ``axis`` ('x', 'y' or 'z') by ``angle`` : (T,) rad."""
    c, s = np.cos(angle), np.sin(angle)
    one, zero = np.ones_like(angle), np.zeros_like(angle)
    if axis == "x":
        rows = [[one, zero, zero], [zero, c, -s], [zero, s, c]]
    elif axis == "y":
        rows = [[c, zero, s], [zero, one, zero], [-s, zero, c]]
    else:
        rows = [[c, -s, zero], [s, c, zero], [zero, zero, one]]
    return np.moveaxis(np.array(rows), (0, 1), (1, 2))


def forward_kinematics(
    root_position: np.ndarray, local_rotations: np.ndarray, rest_pose: np.ndarray = REST_POSE
) -> np.ndarray:
    """Pose the stick figure.

    root_position : (T, 3) float, where hip_center goes.
    local_rotations : (T, 20, 3, 3) float; joint p's rotation turns every bone below p
        (the root's turns the whole body about hip_center).
    Returns joints : (T, 20, 3) float.
    """
    n_frames = root_position.shape[0]
    offsets = rest_pose - rest_pose[np.maximum(PARENTS, 0)]
    global_rot = np.empty((n_frames, N_JOINTS, 3, 3))
    joints = np.empty((n_frames, N_JOINTS, 3))
    global_rot[:, 0] = local_rotations[:, 0]
    joints[:, 0] = root_position
    for j in range(1, N_JOINTS):
        p = PARENTS[j]
        joints[:, j] = joints[:, p] + global_rot[:, p] @ offsets[j]
        global_rot[:, j] = global_rot[:, p] @ local_rotations[:, j]
    return joints


def _piecewise_linear_profile(
    t: np.ndarray, rng: np.random.Generator, peak: float, n_cycles: int
) -> np.ndarray:
    """angle : (T,) float, raise / hold / lower / rest cycles with sudden starts and stops."""
    knots_t = [0.0]
    knots_v = [0.0]
    duration = float(t[-1]) if t.size > 1 else 1.0
    segment = duration / (4 * n_cycles)
    for _ in range(n_cycles):
        level = peak * rng.uniform(0.6, 1.0)
        for value in (level, level, 0.0, 0.0):
            knots_t.append(knots_t[-1] + segment * rng.uniform(0.7, 1.3))
            knots_v.append(value)
    return np.interp(t, np.array(knots_t) * duration / max(knots_t[-1], 1e-9), np.array(knots_v))


def synth_motion(n_frames: int, fps: float, motion: Motion, rng: np.random.Generator) -> np.ndarray:
    """Ground-truth joints : (n_frames, 20, 3) float in world metres for one of ``MOTIONS``.

    Amplitudes, frequencies and phases are drawn from ``rng`` so different seeds give different
    (but same-kind) motions.
    """
    t = np.arange(n_frames) / fps
    local = np.broadcast_to(np.eye(3), (n_frames, N_JOINTS, 3, 3)).copy()
    root = np.tile(REST_POSE[0], (n_frames, 1))
    deg = np.pi / 180.0

    if motion == "walk_arm_raise":
        w_walk = 2 * np.pi * rng.uniform(0.8, 1.1)
        w_arm = 2 * np.pi * rng.uniform(0.3, 0.5)
        phase = rng.uniform(0, 2 * np.pi)
        arm_peak = rng.uniform(80, 150) * deg
        root[:, 1] += rng.uniform(0.3, 0.8) * t
        root[:, 2] += 0.015 * np.sin(2 * w_walk * t + phase)
        local[:, Joint.HIP_CENTER] = _rotation("z", 5 * deg * np.sin(w_walk * t + phase))
        swing = 25 * deg * np.sin(w_walk * t + phase)
        raise_ = arm_peak * (1 - np.cos(w_arm * t)) / 2
        local[:, Joint.SHOULDER_LEFT] = _rotation("y", raise_) @ _rotation("x", -0.4 * swing)
        local[:, Joint.SHOULDER_RIGHT] = _rotation("y", -raise_) @ _rotation("x", 0.4 * swing)
        elbow = (15 + 10 * np.sin(w_walk * t)) * deg
        local[:, Joint.ELBOW_LEFT] = _rotation("x", elbow)
        local[:, Joint.ELBOW_RIGHT] = _rotation("x", elbow)
        local[:, Joint.HIP_LEFT] = _rotation("x", swing)
        local[:, Joint.HIP_RIGHT] = _rotation("x", -swing)
        knee_l = -35 * deg * (1 + np.sin(w_walk * t + phase - np.pi / 3)) / 2
        knee_r = -35 * deg * (1 + np.sin(w_walk * t + phase - np.pi / 3 + np.pi)) / 2
        local[:, Joint.KNEE_LEFT] = _rotation("x", knee_l)
        local[:, Joint.KNEE_RIGHT] = _rotation("x", knee_r)
    elif motion == "jumping_jacks":
        w = 2 * np.pi * rng.uniform(0.7, 1.0)
        phase = rng.uniform(0, 0.5)
        open_ = (1 - np.cos(w * t + phase)) / 2
        arm = rng.uniform(120, 160) * deg * open_
        leg = rng.uniform(10, 16) * deg * open_
        root[:, 2] += 0.06 * np.abs(np.sin(w * t + phase))
        local[:, Joint.SHOULDER_LEFT] = _rotation("y", arm)
        local[:, Joint.SHOULDER_RIGHT] = _rotation("y", -arm)
        local[:, Joint.ELBOW_LEFT] = _rotation("y", 0.2 * arm)
        local[:, Joint.ELBOW_RIGHT] = _rotation("y", -0.2 * arm)
        local[:, Joint.HIP_LEFT] = _rotation("y", leg)
        local[:, Joint.HIP_RIGHT] = _rotation("y", -leg)
        bend = -10 * deg * (1 - open_)
        local[:, Joint.KNEE_LEFT] = _rotation("x", bend)
        local[:, Joint.KNEE_RIGHT] = _rotation("x", bend)
    elif motion == "reach_hold":
        left = _piecewise_linear_profile(t, rng, rng.uniform(70, 110) * deg, n_cycles=2)
        right = _piecewise_linear_profile(t, rng, rng.uniform(70, 110) * deg, n_cycles=2)
        squat = _piecewise_linear_profile(t, rng, rng.uniform(15, 30) * deg, n_cycles=1)
        local[:, Joint.SHOULDER_LEFT] = _rotation("x", left)
        local[:, Joint.SHOULDER_RIGHT] = _rotation("x", right)
        local[:, Joint.ELBOW_LEFT] = _rotation("x", 0.3 * left)
        local[:, Joint.ELBOW_RIGHT] = _rotation("x", 0.3 * right)
        local[:, Joint.HIP_LEFT] = _rotation("x", squat)
        local[:, Joint.HIP_RIGHT] = _rotation("x", squat)
        local[:, Joint.KNEE_LEFT] = _rotation("x", -2 * squat)
        local[:, Joint.KNEE_RIGHT] = _rotation("x", -2 * squat)
        local[:, Joint.ANKLE_LEFT] = _rotation("x", squat)
        local[:, Joint.ANKLE_RIGHT] = _rotation("x", squat)
        local[:, Joint.SPINE] = _rotation("x", 0.3 * squat)
        posed = forward_kinematics(root, local)
        # Keep the lower foot joint on its rest height: the squat lowers the pelvis.
        feet = [Joint.ANKLE_LEFT, Joint.FOOT_LEFT, Joint.ANKLE_RIGHT, Joint.FOOT_RIGHT]
        root[:, 2] -= posed[:, feet, 2].min(axis=1) - REST_POSE[feet, 2].min()
    else:  # pragma: no cover - Literal guards this
        raise ValueError(f"unknown motion {motion!r}; choose one of {MOTIONS}")
    return forward_kinematics(root, local)


@dataclass(frozen=True)
class CorruptedSequence:
    """What a per-frame extractor might return for a true sequence.

    joints : (T, 20, 3) float, NaN for missing frames.
    confidence : (T, 20) float, 0 for missing, 1 otherwise (garbage frames claim 1 too).
    swapped : (T, 2) bool, [arms, legs] labels exchanged in that frame.
    missing : (T,) bool; garbage : (T,) bool.
    """

    joints: np.ndarray
    confidence: np.ndarray
    swapped: np.ndarray
    missing: np.ndarray
    garbage: np.ndarray


LIMB_PAIRS = (
    (np.array(LEFT_ARM), np.array(RIGHT_ARM)),
    (np.array(LEFT_LEG), np.array(RIGHT_LEG)),
)


def corrupt(
    truth: np.ndarray,
    rng: np.random.Generator,
    noise_sigma: float = 0.01,
    swap_fraction: float = 0.0,
    missing_fraction: float = 0.0,
    n_garbage: int = 0,
) -> CorruptedSequence:
    """Corrupt ``truth`` (T, 20, 3): per-axis noise (m), swapped-limb, missing and garbage frames.

    Swapped frames each exchange the arms or the legs (one pair, chosen at random); missing and
    garbage frames are disjoint from each other and from the swapped ones. A garbage frame puts
    every joint somewhere uniformly random within 1 m of the true hip_center.
    """
    n_frames = truth.shape[0]
    joints = truth + rng.normal(0.0, noise_sigma, truth.shape)
    confidence = np.ones((n_frames, N_JOINTS))
    order = rng.permutation(n_frames)
    n_swap = int(round(swap_fraction * n_frames))
    n_missing = int(round(missing_fraction * n_frames))
    swap_frames = order[:n_swap]
    missing_frames = order[n_swap : n_swap + n_missing]
    garbage_frames = order[n_swap + n_missing : n_swap + n_missing + n_garbage]

    swapped = np.zeros((n_frames, 2), dtype=bool)
    for frame in swap_frames:
        pair = int(rng.integers(2))
        left, right = LIMB_PAIRS[pair]
        joints[frame, np.concatenate([left, right])] = joints[frame, np.concatenate([right, left])]
        swapped[frame, pair] = True

    missing = np.zeros(n_frames, dtype=bool)
    missing[missing_frames] = True
    joints[missing] = np.nan
    confidence[missing] = 0.0

    garbage = np.zeros(n_frames, dtype=bool)
    garbage[garbage_frames] = True
    for frame in garbage_frames:
        joints[frame] = truth[frame, 0] + rng.uniform(-1.0, 1.0, (N_JOINTS, 3))
    return CorruptedSequence(joints, confidence, swapped, missing, garbage)
