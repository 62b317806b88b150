"""CSV, TRC (OpenSim) and C3D exports: re-read, trajectories compared with the sequence."""

from __future__ import annotations

import csv
import io
import warnings
from collections.abc import Callable

import c3d
import numpy as np
import pytest

from stc_service.export.c3d import c3d_bytes
from stc_service.export.checks import ExportError
from stc_service.export.csv_export import csv_bytes, csv_header
from stc_service.export.trc import WORLD_TO_OPENSIM, trc_bytes
from stc_service.skeleton.joints import JOINT_NAMES, N_JOINTS, Joint
from stc_service.skeleton.sequence import SkeletonSequence
from tests.test_export_helpers import FPS, synthetic_take


def _take_with_gaps() -> SkeletonSequence:
    """12 frames, indices 20..33 without 25 and 26, two joints missing in frame 22."""
    take = synthetic_take("walk_arm_raise", 12, np.random.default_rng(21))
    joints = take.joints.copy()
    joints[2, Joint.HAND_LEFT] = np.nan
    joints[2, Joint.FOOT_RIGHT] = np.nan
    confidence = take.confidence.copy()
    confidence[2, [Joint.HAND_LEFT, Joint.FOOT_RIGHT]] = 0.0
    indices = np.r_[20:25, 27:34]
    return SkeletonSequence.from_arrays(joints, FPS, "initial", confidence, indices)


def test_csv_has_a_row_per_frame_with_positions_and_confidence() -> None:
    take = _take_with_gaps()
    rows = list(csv.reader(io.StringIO(csv_bytes(take).decode("utf-8"))))
    assert rows[0] == csv_header()
    assert rows[0][:6] == [
        "frame",
        "t",
        "hip_center_x",
        "hip_center_y",
        "hip_center_z",
        "hip_center_conf",
    ]
    assert len(rows[0]) == 2 + 4 * N_JOINTS + 1 and len(rows) == 1 + take.n_frames
    assert rows[0][-1] == "filled" and all(r[-1] == "" for r in rows[1:])
    body = [r[:-1] for r in rows[1:]]
    assert [int(r[0]) for r in body] == take.frame_indices.tolist()
    assert np.allclose([float(r[1]) for r in body], take.frame_indices / FPS, atol=1e-6)
    cells = np.array([[float(c) if c else np.nan for c in r[2:]] for r in body])
    cells = cells.reshape(take.n_frames, N_JOINTS, 4)
    both_missing = np.isnan(cells[..., :3]) == np.isnan(take.joints)
    assert both_missing.all() and np.isnan(cells[2, Joint.HAND_LEFT, :3]).all()
    assert np.nanmax(np.abs(cells[..., :3] - take.joints)) < 1e-6
    assert np.abs(cells[..., 3] - take.confidence).max() < 1e-4


def _read_trc(text: str) -> tuple[list[list[str]], np.ndarray, np.ndarray, np.ndarray]:
    """(header rows, frame numbers, times, markers (T, 20, 3) with NaN where blank)."""
    lines = text.split("\n")
    header = [line.split("\t") for line in lines[:5]]
    assert lines[5] == "" and lines[-1] == ""
    data = [line.split("\t") for line in lines[6:-1]]
    assert {len(row) for row in data} == {2 + 3 * N_JOINTS}
    values = np.array([[float(c) if c else np.nan for c in row] for row in data])
    return header, values[:, 0], values[:, 1], values[:, 2:].reshape(len(data), N_JOINTS, 3)


def test_trc_follows_the_opensim_header_in_millimetres() -> None:
    take = _take_with_gaps()
    header, frames, times, markers = _read_trc(trc_bytes(take, filename="walk.trc").decode())
    assert header[0] == ["PathFileType", "4", "(X/Y/Z)", "walk.trc"]
    fields = dict(zip(header[1], header[2], strict=True))
    assert float(fields["DataRate"]) == FPS and float(fields["CameraRate"]) == FPS
    assert int(fields["NumFrames"]) == take.n_frames and int(fields["NumMarkers"]) == N_JOINTS
    assert fields["Units"] == "mm" and int(fields["OrigDataStartFrame"]) == 21
    assert header[3][:2] == ["Frame#", "Time"]
    assert [name for name in header[3][2:] if name] == list(JOINT_NAMES)
    assert header[3][2::3] == list(JOINT_NAMES)
    assert header[4][2:5] == ["X1", "Y1", "Z1"] and header[4][-1] == f"Z{N_JOINTS}"
    assert np.array_equal(frames, take.frame_indices + 1)
    assert np.allclose(times, take.frame_indices / FPS, atol=1e-6)
    world = markers @ WORLD_TO_OPENSIM / 1000.0
    assert (np.isnan(world) == np.isnan(take.joints)).all()
    assert np.nanmax(np.abs(world - take.joints)) < 1e-6
    up = markers[:, Joint.HEAD, 1] - markers[:, Joint.ANKLE_LEFT, 1]
    assert (up > 1400).all()  # OpenSim Y up, mm
    assert (markers[:, Joint.SHOULDER_RIGHT, 2] > markers[:, Joint.SHOULDER_LEFT, 2]).all()


def test_c3d_rereads_with_the_same_trajectories() -> None:
    take = _take_with_gaps()
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="No analog data found in file.")
        reader = c3d.Reader(io.BytesIO(c3d_bytes(take)))
        frames = list(reader.read_frames())
    assert [label.strip() for label in reader.point_labels] == list(JOINT_NAMES)
    assert reader.point_rate == pytest.approx(FPS)
    assert reader.get("POINT:UNITS").string_value.strip() == "mm"
    assert reader.first_frame == 21 and reader.last_frame == 34
    numbers = [number for number, _, _ in frames]
    assert numbers == list(range(21, 35))  # the gap 25, 26 is kept as frames
    points = np.stack([p for _, p, _ in frames])
    valid = points[..., 3] >= 0
    slots = take.frame_indices - 20
    assert not valid[[5, 6]].any()
    present = np.isfinite(take.joints).all(axis=2)
    assert np.array_equal(valid[slots], present)
    error = np.abs(points[slots][..., :3] / 1000.0 - take.joints)[present]
    print(f"C3D round trip max {error.max() * 1000:.5f} mm")
    assert error.max() < 1e-6


@pytest.mark.parametrize("export", [csv_bytes, trc_bytes, c3d_bytes])
def test_table_exports_refuse_empty_and_unordered_takes(
    export: Callable[[SkeletonSequence], bytes],
) -> None:
    with pytest.raises(ExportError, match="no frames"):
        export(SkeletonSequence.from_arrays(np.zeros((0, N_JOINTS, 3)), FPS, "final"))
    take = synthetic_take("reach_hold", 3, np.random.default_rng(22))
    backwards = SkeletonSequence.from_arrays(
        take.joints, FPS, "final", frame_indices=np.array([4, 3, 5])
    )
    with pytest.raises(ExportError, match="increase"):
        export(backwards)
