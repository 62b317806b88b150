"""Skeleton CSV: one row per frame, world metres (+z up).

Columns: ``frame`` (the capture's frame index), ``t`` (seconds, frame / fps), then for every
joint in table order ``<joint>_x, <joint>_y, <joint>_z, <joint>_conf``, and last ``filled``:
the joints of that frame that the export's gap policy filled, separated by spaces (empty when
all were measured; filled joints also have confidence 0). A joint missing in a frame has empty
x, y, z cells (its confidence is still written, normally 0).
"""

from __future__ import annotations

import numpy as np

from stc_service.export.checks import check_exportable
from stc_service.skeleton.joints import JOINT_NAMES, N_JOINTS
from stc_service.skeleton.sequence import SkeletonSequence


def csv_header() -> list[str]:
    """The column names: frame, t, x, y, z, conf per joint, filled (83 columns)."""
    per_joint = [f"{name}_{field}" for name in JOINT_NAMES for field in ("x", "y", "z", "conf")]
    return ["frame", "t", *per_joint, "filled"]


def csv_bytes(sequence: SkeletonSequence, filled: np.ndarray | None = None) -> bytes:
    """The sequence as CSV (UTF-8, ``\\n`` line ends); filled : (T, 20) bool or None.

    ExportError for an empty sequence.
    """
    check_exportable(sequence, "CSV")
    if filled is None:
        filled = np.zeros((sequence.n_frames, N_JOINTS), dtype=bool)
    rows = [",".join(csv_header())]
    for index, points, confidence, filled_row in zip(
        sequence.frame_indices, sequence.joints, sequence.confidence, filled, strict=True
    ):
        cells = [str(int(index)), f"{int(index) / sequence.fps:.6f}"]
        for point, conf in zip(points, confidence, strict=True):
            cells += [f"{v:.6f}" for v in point] if np.isfinite(point).all() else ["", "", ""]
            cells.append(f"{conf:.4f}")
        cells.append(" ".join(JOINT_NAMES[j] for j in np.flatnonzero(filled_row)))
        rows.append(",".join(cells))
    return ("\n".join(rows) + "\n").encode("utf-8")
