"""The plots a person keeps: a legend and axis labels, the reference matched by frame index,
and the time-series view whose lines carry the measured values (read back from the figure)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from stc_service.cli import main
from stc_service.export.plot import match_reference, save_figure, skeleton_figure
from stc_service.export.skeleton_json import write_skeleton
from stc_service.export.timeseries import joint_speeds, timeseries_figure
from stc_service.skeleton.joints import Joint
from stc_service.skeleton.sequence import SkeletonSequence
from tests.test_export_helpers import FPS, synthetic_take


def _offset_reference() -> tuple[SkeletonSequence, SkeletonSequence]:
    """A prediction of frames 10..29 and a reference of frames 0..24: 15 frames in common."""
    truth = synthetic_take("walk_arm_raise", 30, np.random.default_rng(91))
    prediction = SkeletonSequence.from_arrays(
        truth.joints[10:] + 0.01, FPS, "final", frame_indices=truth.frame_indices[10:]
    )
    reference = SkeletonSequence(
        truth.joints[:25],
        truth.confidence[:25],
        FPS,
        "truth",
        truth.frame_indices[:25],
    )
    return prediction, reference


def test_the_reference_is_matched_by_frame_index_not_list_position() -> None:
    prediction, reference = _offset_reference()
    rows = match_reference(prediction, reference)
    assert rows.tolist() == list(range(10, 25)) + [-1] * 5
    matched = reference.joints[rows[:15]]
    assert np.abs(prediction.joints[:15] - matched).max() == pytest.approx(0.01)


def test_the_frame_figure_has_a_legend_axis_labels_and_the_matched_reference() -> None:
    prediction, reference = _offset_reference()
    fig = skeleton_figure(prediction, [0, 19], reference)
    labels = [t.get_text() for legend in fig.legends for t in legend.get_texts()]
    assert labels == ["left limbs", "right limbs", "midline", "reference (truth)"]
    first, *_, last = fig.axes
    assert first.get_xlabel() == "x (m)" and first.get_zlabel() == "z (m)"
    assert "frame 10" in first.get_title() and "no reference" not in first.get_title()
    assert "frame 29" in last.get_title() and "no reference" in last.get_title()
    dashed = [line for line in first.get_lines() if line.get_linestyle() == "--"]
    assert len(dashed) == 19  # every reference bone, drawn from frame 10 of the reference
    z = np.concatenate([line.get_data_3d()[2] for line in dashed])
    assert np.isin(np.round(z, 9), np.round(reference.joints[10, :, 2], 9)).all()


def test_the_time_series_draws_the_values_speed_and_flagged_frames(tmp_path: Path) -> None:
    take = synthetic_take("jumping_jacks", 40, np.random.default_rng(92))
    flagged = SkeletonSequence(
        take.joints, take.confidence, FPS, "final", take.frame_indices, ((7, "swap"),)
    )
    fig = timeseries_figure(flagged, (Joint.HAND_LEFT, Joint.FOOT_RIGHT))
    x_axis, _, z_axis, speed_axis, confidence_axis = fig.axes
    assert z_axis.get_ylabel() == "z (m)" and confidence_axis.get_xlabel() == "time (s)"
    t, hand_z = z_axis.get_lines()[0].get_data()
    assert np.allclose(t, take.frame_indices / FPS) and np.allclose(hand_z, take.joints[:, 7, 2])
    _, speed = speed_axis.get_lines()[1].get_data()
    step = np.linalg.norm(take.joints[21, Joint.FOOT_RIGHT] - take.joints[19, Joint.FOOT_RIGHT])
    assert speed[20] == pytest.approx(step * FPS / 2)  # central difference, m/s
    assert np.allclose(speed, joint_speeds(flagged)[:, Joint.FOOT_RIGHT])
    labels = [t.get_text() for legend in fig.legends for t in legend.get_texts()]
    assert labels == ["hand_left", "foot_right", "flagged frames (1)"]
    (band,) = x_axis.patches
    assert band.get_x() == pytest.approx(6.5 / FPS)
    out = save_figure(fig, tmp_path / "ts.png")
    assert out.read_bytes()[:4] == b"\x89PNG"


def test_stc_plot_timeseries_from_the_command_line(tmp_path: Path) -> None:
    prediction, reference = _offset_reference()
    pred_path, ref_path = tmp_path / "pred.json", tmp_path / "ref.json"
    write_skeleton(pred_path, prediction)
    write_skeleton(ref_path, reference)
    out = tmp_path / "ts.png"
    argv = ["plot", str(pred_path), "-o", str(out), "--timeseries", "--reference", str(ref_path)]
    assert main([*argv, "--joints", "hand_left,knee_right"]) == 0
    assert out.stat().st_size > 10_000
    assert main([*argv, "--joints", "elbow"]) == 2
