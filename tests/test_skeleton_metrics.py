"""Evaluation metrics against hand-computed values."""

from __future__ import annotations

import json

import numpy as np
import pytest
from skeleton_synth import REST_POSE

from stc_service.skeleton.joints import JOINT_NAMES, LEFT_ARM, RIGHT_ARM, Joint
from stc_service.skeleton.metrics import MetricsInputError, evaluate, format_table


def _static(n_frames: int) -> np.ndarray:
    return np.repeat(REST_POSE[None], n_frames, axis=0)


def test_position_figures_match_hand_computation() -> None:
    gt = _static(2)
    pred = gt.copy()
    pred[0, Joint.HEAD, 0] += 0.03  # 3 cm: within 5 cm
    pred[0, Joint.HAND_LEFT, 2] += 0.07  # 7 cm: within 10 cm only
    pred[1, Joint.FOOT_RIGHT, 1] += 0.12  # 12 cm: within neither
    pred[1, Joint.KNEE_LEFT] = np.nan  # not found
    report = evaluate(pred, gt, fps=30.0)

    n_found = 2 * 20 - 1
    assert report.mpjpe == pytest.approx((0.03 + 0.07 + 0.12) / n_found)
    assert report.completeness == pytest.approx(n_found / 40)
    assert report.pck_5cm == pytest.approx((n_found - 2) / 40)
    assert report.pck_10cm == pytest.approx((n_found - 1) / 40)
    assert report.per_joint_mpjpe[Joint.HEAD] == pytest.approx(0.015)
    assert report.per_joint_mpjpe[Joint.HAND_LEFT] == pytest.approx(0.035)
    assert report.per_joint_mpjpe[Joint.KNEE_LEFT] == pytest.approx(0.0)  # found once, exact
    assert report.per_joint_completeness[Joint.KNEE_LEFT] == pytest.approx(0.5)
    assert report.swap_rate_arms == 0.0 and report.swap_rate_legs == 0.0


def test_swap_rate_counts_frames_with_exchanged_limbs() -> None:
    gt = _static(4)
    pred = gt.copy()
    arms = list(LEFT_ARM) + list(RIGHT_ARM)
    pred[2, arms] = gt[2, list(RIGHT_ARM) + list(LEFT_ARM)]
    report = evaluate(pred, gt, fps=30.0)
    assert report.swap_rate_arms == pytest.approx(0.25)
    assert report.swap_rate_legs == 0.0


def test_acceleration_error_matches_hand_computation() -> None:
    gt = _static(3)
    pred = gt.copy()
    pred[1, Joint.SPINE, 0] += 0.01  # Δ² = −0.02 m at 10 fps → 2 m/s² for one of 20 joints
    report = evaluate(pred, gt, fps=10.0)
    assert report.accel_error == pytest.approx(2.0 / 20)
    # a joint missing in the middle frame drops out of the acceleration average
    pred[1, Joint.HEAD] = np.nan
    assert evaluate(pred, gt, fps=10.0).accel_error == pytest.approx(2.0 / 19)


def test_report_serialises_and_tabulates() -> None:
    gt = _static(3)
    pred = gt + 0.01
    pred[:, Joint.HAND_RIGHT] = np.nan  # never found: NaN per-joint MPJPE
    report = evaluate(pred, gt, fps=30.0)
    data = json.loads(json.dumps(report.to_dict()))
    assert data["per_joint_mpjpe"]["hand_right"] is None
    assert data["per_joint_mpjpe"]["head"] == pytest.approx(np.sqrt(3) * 0.01)
    assert data["completeness"] == pytest.approx(19 / 20)
    table = format_table(report)
    assert all(name in table for name in JOINT_NAMES)
    assert "1.73" in table  # head MPJPE in cm
    assert "n/a" in table  # the never-found hand


def test_mismatched_shapes_are_rejected() -> None:
    with pytest.raises(MetricsInputError, match="differ"):
        evaluate(_static(3), _static(4), fps=30.0)
    with pytest.raises(MetricsInputError, match="fps"):
        evaluate(_static(3), _static(3), fps=0.0)
