"""The L0 spatial-temporal adjustment and the sequence adjustment around it.

Ground truth is built here (piecewise-linear trajectories) or by ``skeleton_synth`` (a kinematic
stick figure); where ../shared/data is present, real CMU motion retargeted onto the simulated
body is used too. Seeds below 100 only (the defaults were calibrated on seeds 100-102).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from skeleton_synth import MOTIONS, corrupt, synth_motion

from stc_service.skeleton.align import align_left_right
from stc_service.skeleton.joints import BONES, N_JOINTS, PARENTS, Joint
from stc_service.skeleton.l0 import (
    PAPER_BETA,
    L0Params,
    SkeletonArrayError,
    break_frames,
    data_target,
    l0_adjust,
    l0_solve,
    penalised_normal_bands,
    solve_penalised,
)
from stc_service.skeleton.metrics import EvalReport, evaluate
from stc_service.skeleton.temporal import (
    AdjustError,
    AdjustParams,
    adjust_sequence,
    jittery_joints,
)

FPS = 30.0


def _second_difference_matrix(n: int) -> np.ndarray:
    d = np.zeros((n, n))
    for r in range(1, n - 1):
        d[r, r - 1 : r + 2] = (1.0, -2.0, 1.0)
    return d


def _piecewise_linear(
    rng: np.random.Generator,
    n_frames: int = 120,
    n_breaks: int = 3,
    shared: np.ndarray | None = None,
) -> tuple[np.ndarray, list[np.ndarray]]:
    """truth : (T, 20, 3) piecewise linear per joint, and each joint's break frames (random,
    or ``shared`` by all joints)."""
    truth = np.empty((n_frames, N_JOINTS, 3))
    breaks = []
    for j in range(N_JOINTS):
        while shared is None:  # breaks at least 15 frames apart and from the ends
            frames = np.sort(rng.choice(np.arange(15, n_frames - 15), n_breaks, replace=False))
            if np.all(np.diff(frames) >= 15):
                break
        if shared is not None:
            frames = shared
        velocity = [rng.uniform(-0.02, 0.02, 3)]
        for _ in frames:  # each break turns the velocity by 3-6 cm/frame
            turn = rng.normal(size=3)
            velocity.append(velocity[-1] + turn / np.linalg.norm(turn) * rng.uniform(0.03, 0.06))
        piece = np.searchsorted(frames, np.arange(n_frames), side="right")
        steps = np.array(velocity)[piece]
        truth[:, j] = rng.uniform(-1, 1, 3) + np.concatenate(
            [[np.zeros(3)], np.cumsum(steps[:-1], 0)]
        )
        breaks.append(frames)
    return truth, breaks


# ---------------------------------------------------------------------------------------------
# The solver's pieces


def test_banded_system_matches_dense_matrix() -> None:
    rng = np.random.default_rng(3)
    for n in (1, 2, 3, 4, 9):
        weight, penalty = rng.uniform(0.1, 1.0, n), rng.uniform(0.0, 5.0, n)
        d = _second_difference_matrix(n)
        dense = np.diag(weight) + d.T @ np.diag(penalty) @ d
        rhs = rng.normal(size=(n, 4))
        assert np.allclose(dense @ solve_penalised(weight, penalty, rhs), rhs, atol=1e-10)
        bands = penalised_normal_bands(weight, penalty)
        assert np.allclose(bands[2], np.diag(dense))
        if n > 2:
            assert np.allclose(bands[1, 1:], np.diag(dense, 1))
            assert np.allclose(bands[0, 2:], np.diag(dense, 2))


def test_parent_term_target_pulls_and_pushes_and_is_translation_invariant() -> None:
    rng = np.random.default_rng(4)
    x = rng.normal(size=(5, N_JOINTS, 3))
    z = data_target(x, epsilon=0.1, beta=PAPER_BETA)
    assert np.array_equal(z[:, Joint.HIP_CENTER], x[:, Joint.HIP_CENTER])
    for j in (Joint.ELBOW_LEFT, Joint.WRIST_RIGHT):
        parent = x[:, PARENTS[j]]
        before = np.linalg.norm(x[:, j] - parent, axis=-1)
        after = np.linalg.norm(z[:, j] - parent, axis=-1)
        expected = 0.9 if PAPER_BETA[j] > 0 else 1.1  # elbow pulled in, wrist pushed out
        assert np.allclose(after, expected * before)
    shift = np.array([0.4, -2.0, 1.5])
    assert np.allclose(data_target(x + shift, 0.1, PAPER_BETA), z + shift)


# ---------------------------------------------------------------------------------------------
# The L0 model


def test_noisy_piecewise_linear_trajectories_recovered_with_their_breaks() -> None:
    rng = np.random.default_rng(5)
    truth, true_breaks = _piecewise_linear(rng)
    noisy = truth + rng.normal(0.0, 0.003, truth.shape)
    # group-sparse (one break per joint, not per coordinate); per coordinate, HQS misses kinks
    # that are small in one axis (measured: most trajectories end up with a wrong break set)
    result = l0_solve(noisy, L0Params(alpha=1 / 0.04**2, group_sparse=True))

    raw = np.linalg.norm(noisy - truth, axis=-1).mean()
    error = np.linalg.norm(result.joints - truth, axis=-1)
    print(
        f"\npiecewise linear, 3 mm noise: raw {1000 * raw:.1f} mm -> {1000 * error.mean():.2f} mm"
    )
    assert error.mean() < 0.3 * raw  # 4.8 mm raw -> about 1 mm
    assert error.max() < 0.01
    for j in range(N_JOINTS):
        found = break_frames(result.breaks[:, j])
        distance_to_true = np.abs(found[:, None] - true_breaks[j][None, :])
        assert np.all(distance_to_true.min(axis=1) <= 1), (j, found, true_breaks[j])
        assert np.all(distance_to_true.min(axis=0) <= 1), (j, found, true_breaks[j])


def test_short_sequences_return_the_data_term_solution() -> None:
    rng = np.random.default_rng(6)
    params = L0Params(epsilon=0.1)
    for n_frames in (1, 2, 3):
        x = rng.normal(size=(n_frames, N_JOINTS, 3))
        out = l0_adjust(x, params)
        assert out.shape == x.shape
        assert np.allclose(out, data_target(x, 0.1, PAPER_BETA), atol=1e-6)
    x = rng.normal(size=(3, N_JOINTS, 3))
    x[1] = np.nan  # the middle frame missing: filled halfway
    out = l0_adjust(x, L0Params())
    assert np.allclose(out[1], 0.5 * (x[0] + x[2]), atol=1e-6)


def test_missing_frames_are_filled() -> None:
    rng = np.random.default_rng(7)
    kinks = np.array([40, 80])
    truth, _ = _piecewise_linear(rng, shared=kinks)
    noisy = truth + rng.normal(0.0, 0.003, truth.shape)
    weights = np.ones(truth.shape[0])
    away = np.flatnonzero(np.abs(np.arange(120)[:, None] - kinks).min(axis=1) >= 4)
    weights[rng.choice(away, 12, replace=False)] = 0.0
    weights[52:58] = 0.0  # and a 6-frame gap inside a straight piece
    noisy[weights == 0] = np.nan
    filled = l0_adjust(noisy, L0Params(alpha=1 / 0.04**2, group_sparse=True), weights)
    assert np.all(np.isfinite(filled))
    error = np.linalg.norm(filled - truth, axis=-1)[weights == 0]
    print(f"\nfilled {int((weights == 0).sum())} frames: mean {1000 * error.mean():.1f} mm")
    assert error.mean() < 0.003 and error.max() < 0.01

    # per-joint weights: one joint lost for 30 frames, the others untouched
    per_joint = np.ones((truth.shape[0], N_JOINTS))
    per_joint[45:75, Joint.HAND_LEFT] = 0.0
    partial = truth + rng.normal(0.0, 0.003, truth.shape)
    partial[45:75, Joint.HAND_LEFT] = np.nan
    out = l0_adjust(partial, L0Params(alpha=1 / 0.04**2, group_sparse=True), per_joint)
    lost = slice(45, 75)
    hand_error = np.linalg.norm(out[lost, Joint.HAND_LEFT] - truth[lost, Joint.HAND_LEFT], axis=-1)
    assert hand_error.max() < 0.01
    others = np.linalg.norm(out - truth, axis=-1)[:, np.arange(N_JOINTS) != Joint.HAND_LEFT]
    assert others.mean() < 0.003


def test_robust_data_term_drops_an_outlier_frame() -> None:
    rng = np.random.default_rng(8)
    truth, _ = _piecewise_linear(rng, n_breaks=2)
    noisy = truth + rng.normal(0.0, 0.003, truth.shape)
    noisy[60] += rng.uniform(-0.5, 0.5, (N_JOINTS, 3))
    plain = l0_solve(noisy, L0Params(alpha=1 / 0.04**2, group_sparse=True))
    robust = l0_solve(noisy, L0Params(alpha=1 / 0.04**2, group_sparse=True, robust=True))
    plain_error = np.linalg.norm(plain.joints[60] - truth[60], axis=-1).mean()
    robust_error = np.linalg.norm(robust.joints[60] - truth[60], axis=-1).mean()
    print(
        f"\noutlier frame: plain L0 {100 * plain_error:.1f} cm, robust {100 * robust_error:.2f} cm"
    )
    assert plain_error > 0.1  # plain L0 keeps the spike (three breaks are cheap)
    assert robust_error < 0.01
    assert np.all(robust.weights[60] == 0.0)
    assert np.mean(robust.weights[np.arange(120) != 60] > 0) > 0.98


def test_constant_bone_lengths_option() -> None:
    rng = np.random.default_rng(9)
    noisy = corrupt(synth_motion(60, FPS, "walk_arm_raise", rng), rng, 0.01).joints
    out = l0_adjust(noisy, L0Params(alpha=1 / 0.02**2, constant_bone_lengths=True))
    lengths = np.stack([np.linalg.norm(out[:, c] - out[:, p], axis=-1) for p, c in BONES], axis=1)
    assert np.all(lengths.std(axis=0) < 1e-9)


def test_bad_shapes_are_rejected_with_a_clear_error() -> None:
    with pytest.raises(SkeletonArrayError, match=r"\(T, 20, 3\)"):
        l0_adjust(np.zeros((5, 19, 3)))
    with pytest.raises(SkeletonArrayError, match="weights"):
        l0_adjust(np.zeros((5, 20, 3)), weights=np.ones(4))
    with pytest.raises(ValueError, match="alpha"):
        L0Params(alpha=0.0)


# ---------------------------------------------------------------------------------------------
# The sequence adjustment (default) beside the paper's form


def _line(name: str, report: EvalReport) -> str:
    return f"{name:<10} MPJPE {100 * report.mpjpe:5.2f} cm  accel {report.accel_error:6.2f} m/s²"


@pytest.mark.parametrize("motion", MOTIONS)
def test_default_adjust_never_worsens_a_clean_sequence(motion: str) -> None:
    truth = synth_motion(120, FPS, motion, np.random.default_rng(11))  # type: ignore[arg-type]
    exact = evaluate(adjust_sequence(truth).joints, truth, FPS)
    print(f"\n{motion}, noiseless: {_line('default', exact)}")
    # noiseless input: left as it is (bone lengths already constant)
    assert exact.mpjpe < 1e-5 and exact.accel_error < 1e-3
    for noise in (0.003, 0.01):
        noisy = corrupt(truth, np.random.default_rng(12), noise)
        before = evaluate(noisy.joints, truth, FPS)
        after = evaluate(adjust_sequence(noisy.joints, noisy.confidence).joints, truth, FPS)
        paper = adjust_sequence(noisy.joints, noisy.confidence, AdjustParams.paper())
        print(f"{motion}, {1000 * noise:.0f} mm noise: {_line('input', before)}")
        print(f"{'':>{len(motion) + 15}}{_line('default', after)}")
        print(f"{'':>{len(motion) + 15}}{_line('paper', evaluate(paper.joints, truth, FPS))}")
        assert after.mpjpe < 0.7 * before.mpjpe
        assert after.accel_error < 0.35 * before.accel_error


@pytest.mark.parametrize("motion", MOTIONS)
def test_align_and_adjust_repair_a_corrupted_sequence(motion: str) -> None:
    rng = np.random.default_rng(13)
    truth = synth_motion(150, FPS, motion, rng)  # type: ignore[arg-type]
    clean = corrupt(truth, np.random.default_rng(14), 0.01)
    bad = corrupt(truth, rng, 0.01, swap_fraction=0.1, missing_fraction=0.05, n_garbage=1)
    clean_figure = evaluate(adjust_sequence(clean.joints, clean.confidence).joints, truth, FPS)
    corrupted = evaluate(bad.joints, truth, FPS)

    aligned = align_left_right(bad.joints, bad.confidence)
    result = adjust_sequence(aligned.joints, aligned.confidence)
    paper = adjust_sequence(aligned.joints, aligned.confidence, AdjustParams.paper())
    final = evaluate(result.joints, truth, FPS)
    paper_final = evaluate(paper.joints, truth, FPS)
    print(f"\n{motion}: {_line('clean adj', clean_figure)}")
    print(f"{motion}: {_line('corrupted', corrupted)}")
    print(f"{motion}: {_line('default', final)}")
    print(f"{motion}: {_line('paper', paper_final)}")

    assert np.all(np.isfinite(result.joints)) and np.all(np.isfinite(paper.joints))
    assert final.completeness == 1.0
    assert final.swap_rate_arms == 0.0 and final.swap_rate_legs == 0.0
    assert final.mpjpe <= 1.5 * clean_figure.mpjpe
    assert final.accel_error * 3 <= corrupted.accel_error
    assert np.all(result.rejected[bad.garbage])  # the garbage frame was dropped
    assert result.rejected.mean() < 0.02


def test_a_joint_that_jitters_alone_is_smoothed_in_a_clean_sequence() -> None:
    rng = np.random.default_rng(31)
    t = np.arange(30) / FPS
    # smooth motion (0.5 Hz, 20 cm), one joint fast (2 Hz, 30 cm): real motion, not noise
    phase = rng.uniform(0, 2 * np.pi, (1, N_JOINTS, 3))
    frequency = np.full((1, N_JOINTS, 1), 0.5)
    amplitude = np.full((1, N_JOINTS, 1), 0.2)
    frequency[0, 11], amplitude[0, 11] = 2.0, 0.3
    truth = amplitude * np.sin(2 * np.pi * frequency * t[:, None, None] + phase) + 1.0
    jittery = truth.copy()
    jittery[:, 7] += rng.normal(0.0, 0.004, (30, 3))  # one joint wobbles by 4 mm
    observed = np.ones((30, N_JOINTS), dtype=bool)

    assert not jittery_joints(truth, observed, 0.001).any()
    assert np.flatnonzero(jittery_joints(jittery, observed, 0.001)).tolist() == [7]
    before = np.linalg.norm(jittery[:, 7] - truth[:, 7], axis=-1).mean()
    adjusted = adjust_sequence(jittery).joints
    after = np.linalg.norm(adjusted[:, 7] - truth[:, 7], axis=-1).mean()
    assert after < 0.8 * before, f"jittery joint {1000 * before:.1f} -> {1000 * after:.1f} mm"
    # the other joints are left as they were
    assert np.abs(np.delete(adjusted - truth, 7, axis=1)).max() < 1e-4


def test_adjust_short_and_incomplete_sequences() -> None:
    rng = np.random.default_rng(15)
    truth = synth_motion(40, FPS, "walk_arm_raise", rng)
    for n_frames in (1, 2, 3):
        out = adjust_sequence(truth[:n_frames]).joints
        assert out.shape == (n_frames, N_JOINTS, 3)
        assert np.abs(out - truth[:n_frames]).max() < 1e-6
    never_seen = truth.copy()
    never_seen[:, Joint.HAND_RIGHT] = np.nan
    out = adjust_sequence(never_seen).joints
    assert np.all(np.isfinite(out))  # copied from the wrist: nothing better is known
    assert np.allclose(out[:, Joint.HAND_RIGHT], out[:, Joint.WRIST_RIGHT])
    with pytest.raises(AdjustError, match="nothing to adjust"):
        adjust_sequence(np.full((5, N_JOINTS, 3), np.nan))


def _bvh_truth(shared_data: Path, name: str, n_frames: int) -> np.ndarray:
    from drivers.sim.body import BodyModel, load_body_asset
    from drivers.sim.bvh import bvh_motion

    body = BodyModel(load_body_asset())
    motion = bvh_motion(shared_data / "bvh" / f"{name}.bvh", body)
    roots, rotations = motion.sample(motion.frame_times(FPS)[:n_frames])
    return body.joints_of(*body.forward_kinematics(rotations, roots))


def test_real_motion_clean_and_corrupted(shared_data: Path) -> None:
    truth = _bvh_truth(shared_data, "131_03", 150)  # CMU start, hop, stop
    exact = evaluate(adjust_sequence(truth).joints, truth, FPS)
    noisy = corrupt(truth, np.random.default_rng(16), 0.01)
    bad = corrupt(truth, np.random.default_rng(17), 0.01, 0.1, 0.05, 1)
    aligned = align_left_right(bad.joints, bad.confidence)
    clean_adj = evaluate(adjust_sequence(noisy.joints, noisy.confidence).joints, truth, FPS)
    final = evaluate(adjust_sequence(aligned.joints, aligned.confidence).joints, truth, FPS)
    paper = adjust_sequence(aligned.joints, aligned.confidence, AdjustParams.paper())
    corrupted = evaluate(bad.joints, truth, FPS)
    print(f"\nCMU 131_03 noiseless: {_line('default', exact)}")
    print(f"CMU 131_03 1 cm noise: {_line('input', evaluate(noisy.joints, truth, FPS))}")
    print(f"CMU 131_03 1 cm noise: {_line('default', clean_adj)}")
    print(f"CMU 131_03 corrupted: {_line('input', corrupted)}")
    print(f"CMU 131_03 corrupted: {_line('default', final)}")
    print(f"CMU 131_03 corrupted: {_line('paper', evaluate(paper.joints, truth, FPS))}")
    # the real body's joints are not exactly rigid: bone-length projection moves them < 0.2 mm
    assert exact.mpjpe < 2e-4 and exact.accel_error < 0.05
    assert clean_adj.mpjpe < 0.7 * evaluate(noisy.joints, truth, FPS).mpjpe
    assert final.mpjpe <= 1.5 * clean_adj.mpjpe
    assert final.accel_error * 3 <= corrupted.accel_error
