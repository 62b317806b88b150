"""The shoulders' width hardly follows the arm's pose with the pull towards the arm's root
ring (``RingPlacement.shoulder_root``, ``ROOT_PULL_PLACEMENT``, opt-in).

The upper-arm ring line puts a shoulder too far in with the arm raised and too far out with it
hanging or held forward; the arm's root ring (at the calibrated ``shoulder_ring``) errs the
other way round, so the shoulder's outward coordinate moves part of the way to it
(docs/skeleton-method.md, issue 11's eighth round).  Scored against ``OWN_ARM_PLACEMENT`` (no
pull) on bodies the weight was not fitted on (it comes from the four calibration bodies).
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from benchmarks import skeleton_protocol as protocol
from stc_service.skeleton.initial import (
    OWN_ARM_PLACEMENT,
    ROOT_PULL_PLACEMENT,
    InitialParams,
    arm_bulk_frame,
    initial_skeleton,
)
from stc_service.skeleton.joints import Joint

SHIPPED = InitialParams(rings=OWN_ARM_PLACEMENT, correction=None)
ROOT_PULL = InitialParams(rings=ROOT_PULL_PLACEMENT, correction=None)
POSES = ("arm-stretch", "walk", "squat")
"""arms raised, hanging, held forward"""


@functools.cache
def _width_errors(shape: str, params: InitialParams) -> tuple[np.ndarray, np.ndarray]:
    """(3,) shoulder-width error (placed minus true, metres) and (3, 2) both shoulders' error
    distances, frame 0 of each of :data:`POSES`."""
    widths, errors = [], []
    for name in POSES:
        motion = next(m for m in protocol.PROTOCOL_MOTIONS if m.name == name)
        cell = protocol.make_cell(shape, motion, n_frames=1, fps=30.0)
        joints, truth = initial_skeleton(cell.vertices[0], cell.faces, params).joints, cell.truth[0]
        pair = [Joint.SHOULDER_LEFT, Joint.SHOULDER_RIGHT]
        placed = np.linalg.norm(joints[pair[0]] - joints[pair[1]])
        true = np.linalg.norm(truth[pair[0]] - truth[pair[1]])
        widths.append(placed - true)
        errors.append(np.linalg.norm(joints[pair] - truth[pair], axis=1))
    return np.array(widths), np.array(errors)


@pytest.mark.parametrize("shape", ["muscular-heavy-man", "heavy-man"])
def test_the_shoulder_width_hardly_follows_the_arms_pose(shape: str) -> None:
    before, before_err = _width_errors(shape, SHIPPED)
    after, after_err = _width_errors(shape, ROOT_PULL)
    print(
        f"\n{shape} width error (arms raised, hanging, forward): {before * 100} -> {after * 100} cm"
    )
    # measured: muscular heavy man -6.2 / +3.7 / +7.2 -> -1.0 / +1.2 / +4.8 cm (spread 13.4 ->
    # 5.8), heavy man -3.4 / +2.9 / +3.4 -> -0.3 / +2.2 / +2.4 (6.8 -> 2.7)
    assert np.ptp(after) < 0.6 * np.ptp(before)
    assert (np.abs(after) < np.abs(before)).all()
    # raised arms: both shoulders nearer their truth (4.9 -> 3.9, 1.8 -> 0.6 cm)
    assert (after_err[0] < before_err[0] - 0.005).all()


def test_the_bulk_frame_turns_with_the_arm() -> None:
    up, outward, forward = np.eye(3)[2], np.eye(3)[0], np.eye(3)[1]
    hanging = arm_bulk_frame(up, outward, forward, -up)
    np.testing.assert_allclose(hanging, (outward, forward), atol=1e-12)
    held_forward = arm_bulk_frame(up, outward, forward, forward)
    # the back of a hanging arm faces backwards; held forward, it faces down
    np.testing.assert_allclose(held_forward, (outward, up), atol=1e-12)
    raised = arm_bulk_frame(up, outward, forward, up)  # no smallest rotation: the trunk's own
    np.testing.assert_allclose(raised, (outward, forward), atol=1e-12)
