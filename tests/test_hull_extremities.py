"""A visual hull's wrists, hands, ankles and feet (``skeleton.hull_extremities``).

The fit recovers offsets planted in the limb frames; left and right get the same offset,
mirrored; a body's own surface is untouched.  And the product's own reconstruction of one
simulated frame (all 50 sim cameras at 1/8 scale, the default studio): its extremity joints
against the true mesh's skeleton, the ring placement alone against the hull settings.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from drivers.config import load_rig
from drivers.sim.actions import make_action
from drivers.sim.appearance_sweep import SweepCase, render_case
from drivers.sim.body import BODY_SHAPES, BodyModel, load_body_asset
from stc_service.jobs.capture_io import camera_calibs, volume_box
from stc_service.reconstruction.pipeline import ReconstructionParams, reconstruct_frame
from stc_service.skeleton.body_fit import body_frame
from stc_service.skeleton.hull_extremities import (
    HULL_EXTREMITY_OFFSETS,
    KIND_OF,
    ExtremityOffsets,
    correct_extremities,
    fit_extremity_offsets,
    limb_frames,
)
from stc_service.skeleton.initial import (
    HULL_PARAMS,
    SURFACE_PARAMS,
    InitialParams,
    initial_skeleton,
)
from stc_service.skeleton.joints import MIRROR, Joint

SIM_50 = Path(__file__).resolve().parent.parent / "rig_config" / "sim-50.yaml"
EXTREMITY_JOINTS = sorted(int(j) for j in KIND_OF)
PLANTED = ExtremityOffsets(
    wrist=(0.025, 0.004, -0.002),
    hand=(0.045, -0.008, 0.003),
    ankle=(0.01, 0.002, -0.02),
    foot=(0.04, 0.006, -0.005),
)


def _poses(n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 20, 3) the simulator's joints over walk and arm-stretch, a few mm of noise."""
    body = BodyModel(load_body_asset(), BODY_SHAPES["default"])
    out = []
    for k in range(n):
        motion = make_action(("walk", "arm-stretch")[k % 2], body)
        joints = body.pose(motion.pose_at(0.3 + 0.37 * k)).joints
        out.append(joints + rng.normal(0.0, 0.003, joints.shape))
    return np.stack(out)


def test_fit_recovers_planted_offsets_and_moves_only_extremities() -> None:
    placed = _poses(6, np.random.default_rng(3))
    reference = np.stack([correct_extremities(p, PLANTED) for p in placed])
    moved = np.linalg.norm(reference - placed, axis=2)
    others = [j for j in range(20) if j not in EXTREMITY_JOINTS]
    assert np.all(moved[:, others] == 0.0)
    assert np.all(moved[:, EXTREMITY_JOINTS] > 0.01)  # every planted offset is > 1 cm
    fitted = fit_extremity_offsets(placed, reference)
    assert np.abs(fitted.matrix() - PLANTED.matrix()).max() < 1e-4  # rounded to 0.1 mm
    again = np.stack([correct_extremities(p, fitted) for p in placed])
    assert np.abs(again - reference).max() < 2e-4


def test_left_and_right_are_mirror_images() -> None:
    """A body mirrored across its sagittal plane gets the mirrored correction."""
    (placed,) = _poses(1, np.random.default_rng(5))
    mirror = np.diag([-1.0, 1.0, 1.0])  # reflect x, then swap the left and right labels
    mirrored = (placed @ mirror)[MIRROR]
    a = correct_extremities(placed, PLANTED)
    b = correct_extremities(mirrored, PLANTED)
    assert np.abs((b @ mirror)[MIRROR] - a).max() < 1e-9


def test_outward_points_away_from_the_midline_on_either_side() -> None:
    """Arms hanging, feet forward (walk): the frames' outward axes along the body's x."""
    (placed,) = _poses(1, np.random.default_rng(9))
    frames, body = limb_frames(placed), body_frame(placed)
    assert body is not None
    left_x = body[:, 0]  # right hip -> left hip
    for joint, column, side in (
        (Joint.HAND_LEFT, 2, 1.0),
        (Joint.HAND_RIGHT, 2, -1.0),
        (Joint.FOOT_LEFT, 1, 1.0),
        (Joint.FOOT_RIGHT, 1, -1.0),
    ):
        assert side * float(frames[joint][:, column] @ left_x) > 0.9
    assert float(frames[Joint.HAND_LEFT][:, 0] @ body[:, 2]) < -0.8  # along: down the arm
    assert float(frames[Joint.FOOT_LEFT][:, 0] @ body[:, 1]) > 0.8  # along: forward


def test_joints_without_a_limb_frame_stay_put() -> None:
    (placed,) = _poses(1, np.random.default_rng(7))
    placed[Joint.ELBOW_LEFT] = np.nan  # no forearm: the left wrist and hand keep their rings
    placed[Joint.FOOT_RIGHT] = np.nan
    out = correct_extremities(placed, PLANTED)
    assert Joint.WRIST_LEFT not in limb_frames(placed)
    for j in (Joint.WRIST_LEFT, Joint.HAND_LEFT):
        assert np.array_equal(out[j], placed[j])
    assert np.isnan(out[Joint.FOOT_RIGHT]).all()
    assert not np.allclose(out[Joint.HAND_RIGHT], placed[Joint.HAND_RIGHT])
    hips = placed.copy()
    hips[Joint.HIP_LEFT] = np.nan  # no body frame: nothing moves
    assert np.array_equal(correct_extremities(hips, PLANTED), hips, equal_nan=True)


def test_only_visual_hulls_get_the_offsets() -> None:
    assert SURFACE_PARAMS.extremities is None
    assert InitialParams().extremities is None
    assert HULL_PARAMS.extremities is HULL_EXTREMITY_OFFSETS


@pytest.fixture(scope="module")
def reconstructed_frame() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One frame of arm-stretch (0.6 s: no training hull's motion), all 50 cameras at 1/8
    scale, the default studio: (hull vertices, hull faces, true vertices, true faces)."""
    rig = load_rig(SIM_50, render_scale=0.125)
    (frame,) = render_case(SweepCase("default", "default"), rig, [0.6])
    params = ReconstructionParams(volume=volume_box(rig), refine=None)
    mesh = reconstruct_frame(frame.images, frame.plates, camera_calibs(rig), params)
    return mesh.vertices, mesh.faces, frame.vertices, frame.faces


def test_reconstructed_hands_and_feet_land_nearer_the_true_meshes(reconstructed_frame) -> None:  # type: ignore[no-untyped-def]
    """The product's hull of one simulated frame: its wrists, hands, ankles and feet against
    the skeleton of the same frame's true mesh (the surface settings), with the rings alone
    (what a hull got before) and with the hull settings (``initial_skeleton``'s defaults).
    The other joints do not move."""
    hull_v, hull_f, true_v, true_f = reconstructed_frame
    true = initial_skeleton(true_v, true_f, SURFACE_PARAMS).joints
    before = initial_skeleton(hull_v, hull_f, InitialParams()).joints
    after = initial_skeleton(hull_v, hull_f).joints
    err_before = np.linalg.norm(before - true, axis=1)
    err_after = np.linalg.norm(after - true, axis=1)
    others = [j for j in range(20) if j not in EXTREMITY_JOINTS]
    assert np.array_equal(before[others], after[others], equal_nan=True)
    ends = [Joint.HAND_LEFT, Joint.HAND_RIGHT, Joint.FOOT_LEFT, Joint.FOOT_RIGHT]
    # measured: hands and feet 7.5 / 8.9 / 8.9 / 4.9 cm -> 3.5 / 4.9 / 5.2 / 1.2 cm
    assert err_before[ends].mean() > 0.065
    assert err_after[ends].mean() < 0.045
    assert np.all(err_before[ends] - err_after[ends] > 0.02)
    # all eight: 6.6 -> 4.0 cm (a 1/8 hull is coarser than the 1/4 ones the offsets are fitted on)
    assert err_after[EXTREMITY_JOINTS].mean() < 0.75 * err_before[EXTREMITY_JOINTS].mean()
