"""C3D motion files, written with the ``c3d`` package (EmbodiedCognition, pure Python).

One 3-D point per joint, labelled with the joint names; float32 millimetres in the world frame
(+z up, as motion-capture labs keep C3D), POINT:RATE = fps, no analog channels. The first frame
number is frame index + 1 (C3D counts from 1). C3D has a fixed rate, so a gap in the frame
indices is written as frames whose points are all invalid, and a joint missing in a frame is an
invalid point (residual -1).

Confidence goes into the residual word (POINT:SCALE = -0.1, so residuals are stored in 0.1 mm
steps, 0 to 25.5): a measured point with confidence c has residual
``RESIDUAL_FLOOR_MM + (1 - c) * RESIDUAL_SPAN_MM`` (0.1 mm at c = 1, 25.1 mm at c = 0; the
larger, the less trusted, as lab tools read residuals), so c = 1 - (r - 0.1) / 25 to within
0.004. A sample that the export's gap policy filled has residual 0, C3D's "modelled data
(filtered or interpolated)". The camera-mask byte is 1 (bit 0) for measured points and 0 for
filled ones: a visual-hull joint is seen by the whole rig, not by identifiable cameras.
"""

from __future__ import annotations

import io
import warnings

import c3d as c3d_lib
import numpy as np

from stc_service.export.checks import check_exportable
from stc_service.skeleton.joints import JOINT_NAMES, N_JOINTS
from stc_service.skeleton.sequence import SkeletonSequence

MILLIMETRES_PER_METRE = 1000.0
NO_ANALOG = "No analog data found in file."
POINT_SCALE = -0.1
"""Negative: float32 points; its magnitude is the residual's step (mm)."""
RESIDUAL_FLOOR_MM = 0.1
RESIDUAL_SPAN_MM = 25.0
MEASURED_CAMERA_MASK = 1


def confidence_residuals(confidence: np.ndarray, filled: np.ndarray) -> np.ndarray:
    """residuals : (T, 20) float mm for confidence : (T, 20) in [0, 1] and filled : (T, 20)."""
    measured = RESIDUAL_FLOOR_MM + (1.0 - np.clip(confidence, 0.0, 1.0)) * RESIDUAL_SPAN_MM
    return np.where(filled, 0.0, measured)


def residual_confidence(residuals: np.ndarray) -> np.ndarray:
    """The inverse of ``confidence_residuals`` for measured points (residual > 0)."""
    return np.clip(1.0 - (residuals - RESIDUAL_FLOOR_MM) / RESIDUAL_SPAN_MM, 0.0, 1.0)


def c3d_bytes(sequence: SkeletonSequence, filled: np.ndarray | None = None) -> bytes:
    """The sequence as a C3D file; filled : (T, 20) bool, samples the gap policy filled.

    ExportError for an empty sequence or unordered frames.
    """
    check_exportable(sequence, "C3D")
    if filled is None:
        filled = np.zeros((sequence.n_frames, N_JOINTS), dtype=bool)
    first = int(sequence.frame_indices[0])
    n_slots = int(sequence.frame_indices[-1]) - first + 1
    points = np.zeros((n_slots, N_JOINTS, 5), dtype=np.float32)
    points[:, :, 3] = -1.0
    slots = sequence.frame_indices - first
    present = np.isfinite(sequence.joints).all(axis=2)
    millimetres = np.where(present[..., None], sequence.joints * MILLIMETRES_PER_METRE, 0.0)
    points[slots, :, :3] = millimetres
    residuals = confidence_residuals(sequence.confidence, filled)
    points[slots, :, 3] = np.where(present, residuals, -1.0)
    points[slots, :, 4] = np.where(present & ~filled, MEASURED_CAMERA_MASK, 0)

    writer = c3d_lib.Writer(
        point_rate=float(sequence.fps),
        analog_rate=0.0,
        point_scale=POINT_SCALE,
        point_units="mm  ",
    )
    writer.set_point_labels(list(JOINT_NAMES))
    writer.set_start_frame(first + 1)
    writer.set_screen_axis("+X", "+Z")
    no_analog = np.zeros((0, 0), dtype=np.float32)
    writer.add_frames([(frame, no_analog) for frame in points])
    out = io.BytesIO()
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=NO_ANALOG, category=UserWarning)
        writer.write(out)
    return out.getvalue()
