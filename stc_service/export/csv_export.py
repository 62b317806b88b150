"""Skeleton CSV: one row per frame, world metres (+z up).

Columns: ``frame`` (the capture's frame index), ``t`` (seconds, frame / fps), then for every
joint in table order ``<joint>_x, <joint>_y, <joint>_z, <joint>_conf``. A joint missing in a
frame has empty x, y, z cells (its confidence is still written, normally 0).
"""

from __future__ import annotations

import numpy as np

from stc_service.export.checks import check_exportable
from stc_service.skeleton.joints import JOINT_NAMES
from stc_service.skeleton.sequence import SkeletonSequence


def csv_header() -> list[str]:
    """The column names: frame, t, then x, y, z, conf per joint (82 columns)."""
    per_joint = [f"{name}_{field}" for name in JOINT_NAMES for field in ("x", "y", "z", "conf")]
    return ["frame", "t", *per_joint]


def csv_bytes(sequence: SkeletonSequence) -> bytes:
    """The sequence as CSV (UTF-8, ``\\n`` line ends); ExportError for an empty sequence."""
    check_exportable(sequence, "CSV")
    rows = [",".join(csv_header())]
    for index, points, confidence in zip(
        sequence.frame_indices, sequence.joints, sequence.confidence, strict=True
    ):
        cells = [str(int(index)), f"{int(index) / sequence.fps:.6f}"]
        for point, conf in zip(points, confidence, strict=True):
            cells += [f"{v:.6f}" for v in point] if np.isfinite(point).all() else ["", "", ""]
            cells.append(f"{conf:.4f}")
        rows.append(",".join(cells))
    return ("\n".join(rows) + "\n").encode("utf-8")
