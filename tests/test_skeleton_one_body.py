"""One body per sequence: the take's head length and pelvis width set in every frame, and the
bones of a clean take kept within 2 % of their own lengths (stc_service/skeleton/one_body.py)."""

from __future__ import annotations

import numpy as np

from benchmarks import skeleton_protocol as protocol
from stc_service.skeleton.joints import Joint
from stc_service.skeleton.one_body import (
    OneBodyParams,
    one_body_per_sequence,
    sequence_lengths,
    steady_bones,
)
from stc_service.skeleton.temporal import AdjustParams, adjust_sequence
from tests.skeleton_synth import synth_motion


def _along(joints: np.ndarray, child: Joint, parent: Joint, shift: np.ndarray) -> None:
    """Move ``child`` by ``shift`` (T,) metres along parent -> child, in place."""
    bone = joints[:, child] - joints[:, parent]
    joints[:, child] += shift[:, None] * bone / np.linalg.norm(bone, axis=1, keepdims=True)


def _noisy_take(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(truth, placed) : (T, 20, 3): the head jumps along its bone (+-3 cm) and the hips
    in and out (+-2 cm each), as the per-frame placement does on a mesh."""
    rng = np.random.default_rng(seed)
    truth = synth_motion(60, 30.0, "jumping_jacks", rng)
    placed = truth.copy()
    n = len(truth)
    _along(placed, Joint.HEAD, Joint.SHOULDER_CENTER, rng.uniform(-0.03, 0.03, n))
    width = rng.uniform(-0.02, 0.02, n)
    mid = 0.5 * (truth[:, Joint.HIP_LEFT] + truth[:, Joint.HIP_RIGHT])
    for hip in (Joint.HIP_LEFT, Joint.HIP_RIGHT):
        out = truth[:, hip] - mid
        placed[:, hip] += width[:, None] * out / np.linalg.norm(out, axis=1, keepdims=True)
    return truth, placed


def test_the_takes_lengths_are_set_in_every_frame() -> None:
    truth, placed = _noisy_take(3)
    confidence = np.ones(truth.shape[:2])
    fixed = one_body_per_sequence(placed, confidence)
    for joint in (Joint.HEAD, Joint.HIP_LEFT, Joint.HIP_RIGHT):
        before = np.linalg.norm(placed[:, joint] - truth[:, joint], axis=1).mean()
        after = np.linalg.norm(fixed[:, joint] - truth[:, joint], axis=1).mean()
        assert before > 0.008 and after < 0.2 * before, (Joint(joint).name, before, after)
    others = [j for j in Joint if j not in (Joint.HEAD, Joint.HIP_LEFT, Joint.HIP_RIGHT)]
    np.testing.assert_array_equal(fixed[:, others], placed[:, others])
    # hip_center's midpoint of the hips stays, the bone directions stay
    np.testing.assert_allclose(
        fixed[:, Joint.HIP_LEFT] + fixed[:, Joint.HIP_RIGHT],
        placed[:, Joint.HIP_LEFT] + placed[:, Joint.HIP_RIGHT],
        atol=1e-12,
    )
    head = fixed[:, Joint.HEAD] - fixed[:, Joint.SHOULDER_CENTER]
    raw = placed[:, Joint.HEAD] - placed[:, Joint.SHOULDER_CENTER]
    cosine = np.einsum("ti,ti->t", head, raw) / np.linalg.norm(head, axis=1)
    np.testing.assert_allclose(cosine, np.linalg.norm(raw, axis=1), rtol=1e-9)
    lengths = np.linalg.norm(head, axis=1)
    assert lengths.std() / lengths.mean() < 1e-9
    # a body whose lengths are constant already is left as it is
    np.testing.assert_allclose(one_body_per_sequence(truth, confidence), truth, atol=1e-12)


def test_weak_and_missing_frames_do_not_measure_the_body() -> None:
    truth, placed = _noisy_take(4)
    confidence = np.ones(truth.shape[:2])
    true_head = float(np.linalg.norm(truth[0, Joint.HEAD] - truth[0, Joint.SHOULDER_CENTER]))
    # a third of the frames with the head tip in the open mouth: 12 cm short, weak
    weak = np.arange(0, 60, 3)
    _along(
        placed, Joint.HEAD, Joint.SHOULDER_CENTER, np.where(np.isin(np.arange(60), weak), -0.12, 0)
    )
    confidence[weak, Joint.HEAD] = 0.2
    placed[5, Joint.HIP_LEFT] = np.nan
    lengths = sequence_lengths(placed, confidence)
    assert abs(lengths["head"] - true_head) < 0.005, lengths
    fixed = one_body_per_sequence(placed, confidence)
    error = np.linalg.norm(fixed[weak, Joint.HEAD] - truth[weak, Joint.HEAD], axis=1)
    assert error.max() < 0.01, error  # the weak frames are placed with the take's length
    assert np.isnan(fixed[5, Joint.HIP_LEFT]).all()
    assert np.isfinite(fixed[5, Joint.HIP_RIGHT]).all()
    # too few confident frames: the length is left alone
    few = one_body_per_sequence(placed[:2], confidence[:2], OneBodyParams(min_frames=3))
    np.testing.assert_array_equal(few, placed[:2])


def test_the_final_stage_runs_the_pass_when_asked_and_the_paper_variant_does_not() -> None:
    """On a noisy take (3 mm per axis on every joint: not a clean sequence, which the final
    stage leaves alone) the final stage with the pass sets the head length; the paper's
    model does not."""
    truth, placed = _noisy_take(5)
    placed = placed + np.random.default_rng(6).normal(0.0, 0.003, placed.shape)
    with_pass = AdjustParams(one_body=OneBodyParams())
    final = adjust_sequence(placed, np.ones(truth.shape[:2]), with_pass).joints
    paper = adjust_sequence(placed, None, AdjustParams.paper()).joints
    head = [
        np.linalg.norm(x[:, Joint.HEAD] - truth[:, Joint.HEAD], axis=1).mean()
        for x in (final, paper)
    ]
    assert head[0] < 0.004 < head[1], head


def _slipped_take(seed: int) -> tuple[np.ndarray, np.ndarray, list[tuple[int, Joint, Joint]]]:
    """(truth, placed, slips) : a clean take (no noise) where a few frames' joints slipped
    along their bone by 8-12 % of its length, as a hand ring or a hip offset does on a mesh;
    slips : (frame, child, parent) of each."""
    rng = np.random.default_rng(seed)
    truth = synth_motion(30, 30.0, "jumping_jacks", rng)
    placed = truth.copy()
    slips = [
        (4, Joint.HAND_LEFT, Joint.WRIST_LEFT),
        (11, Joint.HIP_RIGHT, Joint.HIP_CENTER),
        (20, Joint.SHOULDER_LEFT, Joint.SHOULDER_CENTER),
    ]
    for frame, child, parent in slips:
        bone = truth[frame, child] - truth[frame, parent]
        placed[frame, child] += rng.uniform(0.08, 0.12) * rng.choice([-1.0, 1.0]) * bone
    return truth, placed, slips


def test_steady_bones_bring_a_slipped_frame_back_and_leave_the_rest() -> None:
    truth, placed, slips = _slipped_take(7)
    fixed = steady_bones(placed, 0.02)
    cv_before = protocol.bone_length_cv(placed)
    cv_after = protocol.bone_length_cv(fixed)
    assert cv_before.max() > 0.015 and cv_after.max() <= 0.02 * 0.6, (cv_before, cv_after)
    for frame, child, parent in slips:
        # both ends move half the way: the slipped joint's error drops, its parent takes a
        # smaller share, and the frame's worst joint is nearer the truth
        before, after = (np.linalg.norm(x[frame] - truth[frame], axis=1) for x in (placed, fixed))
        assert after[child] < 0.7 * before[child], (Joint(child).name, before, after)
        assert after.max() < 0.7 * before.max(), (Joint(child).name, before, after)
        assert after[parent] < after[child]
    touched = {frame for frame, _, _ in slips}
    others = [k for k in range(len(truth)) if k not in touched]
    np.testing.assert_array_equal(fixed[others], placed[others])  # frames that kept their bones
    np.testing.assert_allclose(steady_bones(truth, 0.02), truth, atol=1e-12)
    gap = placed.copy()
    gap[3, Joint.ELBOW_RIGHT] = np.nan
    assert np.isnan(steady_bones(gap, 0.02)[3, Joint.ELBOW_RIGHT]).all()


def test_the_final_stage_steadies_the_bones_of_a_clean_take_unless_told_not_to() -> None:
    truth, placed, slips = _slipped_take(8)
    confidence = np.ones(truth.shape[:2])
    final = adjust_sequence(placed, confidence).joints
    left_alone = adjust_sequence(placed, confidence, AdjustParams(steady_bones=None)).joints
    assert protocol.bone_length_cv(final).max() <= 0.02
    assert protocol.bone_length_cv(left_alone).max() > 0.015
    frames = [frame for frame, _, _ in slips]
    worst = [np.linalg.norm(x[frames] - truth[frames], axis=2).max() for x in (final, left_alone)]
    assert worst[0] < 0.7 * worst[1], worst
