"""OpenSim marker files (.trc): one marker per joint, millimetres.

The layout follows OpenSim's TRC reader (tab-separated): ``PathFileType`` line, the
``DataRate ... OrigNumFrames`` names and values, the ``Frame# Time <marker> ...`` line, the
``X1 Y1 Z1 ...`` line, a blank line, then one row per frame. Frame# = frame index + 1 (TRC
counts from 1), Time = frame index / fps (the skeleton JSON's ``t``). A joint missing in a frame
leaves its three fields empty, which OpenSim reads as a missing marker.

Axes are OpenSim's: X forward, Y up, Z to the subject's right, taking "forward" as the
direction the subject faces at the start of a take (world +y): world (x, y, z) -> TRC (y, z, x).
"""

from __future__ import annotations

import numpy as np

from stc_service.export.checks import check_exportable
from stc_service.skeleton.joints import JOINT_NAMES, N_JOINTS
from stc_service.skeleton.sequence import SkeletonSequence

WORLD_TO_OPENSIM = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
"""(3, 3) rotation: world (x, y, z), +z up -> OpenSim (X forward, Y up, Z right)."""

MILLIMETRES_PER_METRE = 1000.0


def trc_bytes(sequence: SkeletonSequence, filename: str = "skeleton.trc") -> bytes:
    """The sequence as a TRC file (UTF-8 text); ``filename`` only fills the first header line.

    Raises ExportError for an empty sequence or frame indices that do not increase.
    """
    check_exportable(sequence, "TRC")
    markers = sequence.joints @ WORLD_TO_OPENSIM.T * MILLIMETRES_PER_METRE
    first = int(sequence.frame_indices[0]) + 1
    rate = f"{sequence.fps:.6g}"
    lines = [
        f"PathFileType\t4\t(X/Y/Z)\t{filename}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\t"
        "OrigDataStartFrame\tOrigNumFrames",
        f"{rate}\t{rate}\t{sequence.n_frames}\t{N_JOINTS}\tmm\t{rate}\t{first}\t"
        f"{sequence.n_frames}",
        "Frame#\tTime\t" + "\t".join(f"{name}\t\t" for name in JOINT_NAMES).rstrip("\t"),
        "\t\t" + "\t".join(f"X{i}\tY{i}\tZ{i}" for i in range(1, N_JOINTS + 1)),
        "",
    ]
    for index, frame in zip(sequence.frame_indices, markers, strict=True):
        cells = [str(int(index) + 1), f"{int(index) / sequence.fps:.6f}"]
        for point in frame:
            cells += [f"{v:.3f}" for v in point] if np.isfinite(point).all() else ["", "", ""]
        lines.append("\t".join(cells))
    return ("\n".join(lines) + "\n").encode("utf-8")
