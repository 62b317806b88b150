"""What every skeleton export checks before it writes anything."""

from __future__ import annotations

import numpy as np

from stc_service.skeleton.joints import JOINT_NAMES
from stc_service.skeleton.sequence import SkeletonSequence


class ExportError(ValueError):
    """A sequence that the chosen export format cannot represent; the message says what to do."""


def check_exportable(sequence: SkeletonSequence, format_name: str) -> None:
    """At least one frame, and frame indices strictly increasing (every format stores time)."""
    if sequence.n_frames == 0:
        raise ExportError(f"{format_name} export: the sequence has no frames (T = 0)")
    steps = np.diff(sequence.frame_indices)
    if (steps <= 0).any():
        at = int(np.flatnonzero(steps <= 0)[0])
        raise ExportError(
            f"{format_name} export: frame indices must increase strictly, but frame "
            f"{int(sequence.frame_indices[at + 1])} follows {int(sequence.frame_indices[at])}"
        )


def check_complete(sequence: SkeletonSequence, format_name: str) -> None:
    """Every joint of every frame present (formats driven by joint rotations cannot skip one)."""
    missing = ~np.isfinite(sequence.joints).all(axis=2)
    if missing.any():
        frames, joints = np.nonzero(missing)
        examples = ", ".join(
            f"frame {int(sequence.frame_indices[f])} {JOINT_NAMES[j]}"
            for f, j in zip(frames[:3], joints[:3], strict=True)
        )
        raise ExportError(
            f"{format_name} export needs every joint in every frame, but the {sequence.stage!r} "
            f"stage lacks {int(missing.sum())} joint positions ({examples}, ...); export with "
            "--gaps fill or --gaps split"
        )


def check_consecutive(sequence: SkeletonSequence, format_name: str) -> None:
    """Frame indices without gaps (formats with a fixed frame time and no time column)."""
    steps = np.diff(sequence.frame_indices)
    if (steps != 1).any():
        at = int(np.flatnonzero(steps != 1)[0])
        raise ExportError(
            f"{format_name} export needs consecutive frames, but frames "
            f"{int(sequence.frame_indices[at]) + 1}..{int(sequence.frame_indices[at + 1]) - 1} "
            "are missing; export with --gaps fill or --gaps split"
        )
