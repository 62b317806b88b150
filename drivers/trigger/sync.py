"""Synchronisation checks for one frame set: timestamp spread and frame-id agreement."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from drivers.base import Frame


@dataclass(frozen=True)
class SyncReport:
    spread_ns: int
    """max - min device timestamp over the delivered frames (0 for fewer than two)."""
    frame_ids_agree: bool
    """Every camera's frame id advanced by as many triggers as fired since its last frame."""
    flags: tuple[str, ...]
    off_step: tuple[str, ...] = ()
    """Cameras whose timestamp is off the frame set's median by more than the tolerance, or
    whose frame id is out of step: the ones to look at."""


def check_sync(
    frames: Mapping[str, Frame],
    tolerance_ns: int,
    expected_frame_ids: Mapping[str, int] | None = None,
) -> SyncReport:
    """Check that the frames of one trigger belong together.

    ``expected_frame_ids`` gives, per camera, the frame id its next frame should carry
    (its previous id plus the triggers fired since); cameras not listed are not checked.
    """
    flags: list[str] = []
    stamps = [f.timestamp_ns for f in frames.values()]
    spread = max(stamps) - min(stamps) if len(stamps) > 1 else 0
    late: list[str] = []
    if spread > tolerance_ns:
        median = float(np.median(stamps))
        late = sorted(c for c, f in frames.items() if abs(f.timestamp_ns - median) > tolerance_ns)
        flags.append(
            f"timestamp spread {spread / 1e6:.3f} ms > tolerance {tolerance_ns / 1e6:.3f} ms"
            + (f" (off the median: {', '.join(late)})" if late else "")
        )
    mismatched = sorted(
        cam
        for cam, frame in frames.items()
        if expected_frame_ids is not None
        and cam in expected_frame_ids
        and frame.frame_id != expected_frame_ids[cam]
    )
    if mismatched:
        flags.append("frame id out of step: " + ", ".join(mismatched))
    return SyncReport(
        spread_ns=int(spread),
        frame_ids_agree=not mismatched,
        flags=tuple(flags),
        off_step=tuple(sorted(set(late) | set(mismatched))),
    )
