"""C3D motion files, written with the ``c3d`` package (EmbodiedCognition, pure Python).

One 3-D point per joint, labelled with the joint names; float32 millimetres in the world frame
(+z up, as motion-capture labs keep C3D), POINT:RATE = fps, no analog channels. The first frame
number is frame index + 1 (C3D counts from 1). C3D has a fixed rate, so a gap in the frame
indices is written as frames whose points are all invalid, and a joint missing in a frame is an
invalid point (residual -1); valid points carry residual 0 ("modelled data").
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


def c3d_bytes(sequence: SkeletonSequence) -> bytes:
    """The sequence as a C3D file; ExportError for an empty sequence or unordered frames."""
    check_exportable(sequence, "C3D")
    first = int(sequence.frame_indices[0])
    n_slots = int(sequence.frame_indices[-1]) - first + 1
    points = np.zeros((n_slots, N_JOINTS, 5), dtype=np.float32)
    points[:, :, 3] = -1.0
    slots = sequence.frame_indices - first
    present = np.isfinite(sequence.joints).all(axis=2)
    millimetres = np.where(present[..., None], sequence.joints * MILLIMETRES_PER_METRE, 0.0)
    points[slots, :, :3] = millimetres
    points[slots, :, 3] = np.where(present, 0.0, -1.0)

    writer = c3d_lib.Writer(point_rate=float(sequence.fps), analog_rate=0.0, point_units="mm  ")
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
