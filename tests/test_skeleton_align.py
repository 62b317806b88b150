"""Left/right alignment: injected limb swaps are undone, and one bad frame flips nothing else."""

from __future__ import annotations

import numpy as np
import pytest
from skeleton_synth import LIMB_PAIRS, MOTIONS, corrupt, synth_motion

from stc_service.skeleton.align import align_left_right
from stc_service.skeleton.joints import LEFT_ARM, N_JOINTS, RIGHT_ARM
from stc_service.skeleton.l0 import SkeletonArrayError
from stc_service.skeleton.metrics import limb_swap_frames

FPS = 30.0


def _swap(joints: np.ndarray, frame: int, pair: int) -> None:
    left, right = LIMB_PAIRS[pair]
    both = np.concatenate([left, right])
    joints[frame, both] = joints[frame, np.concatenate([right, left])]


def _swapped_frames(pred: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """(T, 2) bool: frames where pred's arms / legs are the wrong way round."""
    pairs = [
        (tuple(int(i) for i in left), tuple(int(i) for i in right)) for left, right in LIMB_PAIRS
    ]
    return np.stack(
        [limb_swap_frames(pred, truth, left, right)[0] for left, right in pairs], axis=1
    )


@pytest.mark.parametrize("motion", MOTIONS)
@pytest.mark.parametrize("seed", [0, 1])
def test_ten_percent_random_swaps_are_all_undone(motion: str, seed: int) -> None:
    rng = np.random.default_rng(seed)
    truth = synth_motion(150, FPS, motion, rng)  # type: ignore[arg-type]
    bad = corrupt(truth, rng, noise_sigma=0.01, swap_fraction=0.1, missing_fraction=0.05)
    assert _swapped_frames(bad.joints, truth).sum() >= 14  # the swaps are visible

    result = align_left_right(bad.joints, bad.confidence)
    assert _swapped_frames(result.joints, truth).sum() == 0
    found = ~bad.missing
    assert np.array_equal(result.swapped[found], bad.swapped[found])
    # missing frames stay missing, found ones keep their coordinates (only relabelled)
    assert np.all(np.isnan(result.joints[bad.missing]))
    assert np.allclose(np.sort(result.joints[found], axis=1), np.sort(bad.joints[found], axis=1))


@pytest.mark.parametrize("bad_frame", [0, 40, 149])
def test_one_wild_frame_does_not_flip_the_rest(bad_frame: int) -> None:
    rng = np.random.default_rng(2)
    truth = synth_motion(150, FPS, "walk_arm_raise", rng)
    noisy = corrupt(truth, rng, noise_sigma=0.01).joints
    # the wild frame: every joint somewhere within a metre, and claiming full confidence
    noisy[bad_frame] = truth[bad_frame, 0] + rng.uniform(-1.0, 1.0, (N_JOINTS, 3))
    result = align_left_right(noisy, np.ones((150, N_JOINTS)))
    others = np.arange(150) != bad_frame
    assert not result.swapped[others].any()
    assert _swapped_frames(result.joints, truth)[others].sum() == 0


def test_a_mislabelled_run_and_a_confident_wrong_frame_are_fixed() -> None:
    rng = np.random.default_rng(3)
    truth = synth_motion(120, FPS, "jumping_jacks", rng)
    joints = corrupt(truth, rng, noise_sigma=0.005).joints
    confidence = np.full((120, N_JOINTS), 0.8)
    for frame in range(60, 68):  # eight frames in a row with the arms swapped
        _swap(joints, frame, 0)
    _swap(joints, 20, 1)  # and the single most confident frame has its legs swapped
    confidence[20] = 1.0
    result = align_left_right(joints, confidence)
    assert _swapped_frames(result.joints, truth).sum() == 0
    assert result.swapped[60:68, 0].all() and result.swapped[20, 1]
    assert result.swapped.sum() == 9


def test_gaps_are_bridged_against_the_last_good_frame() -> None:
    rng = np.random.default_rng(4)
    truth = synth_motion(120, FPS, "walk_arm_raise", rng)
    joints = corrupt(truth, rng, noise_sigma=0.005).joints
    joints[50:58] = np.nan  # eight frames lost
    joints[70:80, list(LEFT_ARM)] = np.nan  # the left arm lost for ten frames
    _swap(joints, 58, 0)  # the first frame after the gap swapped
    joints[75, list(RIGHT_ARM)] = joints[75, list(LEFT_ARM)]  # right arm reported as NaN there...
    joints[75, list(LEFT_ARM)] = truth[75, list(RIGHT_ARM)]  # ...and found under the left label
    confidence = np.where(np.all(np.isfinite(joints), axis=-1), 1.0, 0.0)
    result = align_left_right(joints, confidence)
    assert _swapped_frames(result.joints, truth).sum() == 0
    assert result.swapped[58, 0] and result.swapped[75, 0]
    # the confidence travels with the joints
    assert np.all(result.confidence[75, list(RIGHT_ARM)] == 1.0)
    assert np.all(result.confidence[75, list(LEFT_ARM)] == 0.0)


def test_bad_input_is_rejected() -> None:
    with pytest.raises(SkeletonArrayError):
        align_left_right(np.zeros((4, 20, 2)))
    with pytest.raises(SkeletonArrayError, match="confidence"):
        align_left_right(np.zeros((4, 20, 3)), np.ones((4, 19)))
