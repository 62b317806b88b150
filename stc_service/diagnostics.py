"""``stc reconstruct --debug DIR``: a contact sheet of one frame of a capture.

Reads the frame set, computes the silhouettes exactly as the reconstruction does and the
hull from them (a hull that fell apart is drawn too: that is the point), and writes
``DIR/frame_NNNNNN_views.png`` with every view, its silhouette tinted and the hull's
projection outlined, plus a one-line verdict.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import cv2

from drivers.recording import CaptureFormatError
from stc_service.jobs.capture_io import Capture
from stc_service.reconstruction.consistency import ConsistencyParams, hull_agreement
from stc_service.reconstruction.contact_sheet import contact_sheet
from stc_service.reconstruction.errors import ReconstructionError
from stc_service.reconstruction.hull import SilhouetteView, VoxelField, visual_hull
from stc_service.reconstruction.pipeline import ReconstructionParams, silhouettes_of


class DiagnosticsError(ValueError):
    """A capture or frame the contact sheet cannot be made of (a one-line reason)."""


@dataclass(frozen=True)
class DebugSheet:
    """What ``write_debug_sheet`` wrote and found."""

    path: Path
    frame: int
    verdict: str


def write_debug_sheet(
    capture_dir: Path,
    out_dir: Path,
    frame: int | None = None,
    params: ReconstructionParams | None = None,
) -> DebugSheet:
    """Write the contact sheet of ``frame`` (default: the middle frame) into ``out_dir``."""
    try:
        capture = Capture(Path(capture_dir))
    except CaptureFormatError as exc:
        raise DiagnosticsError(str(exc)) from None
    if not capture.frame_indices:
        raise DiagnosticsError(f"{capture_dir}: the capture has no frames")
    index = capture.frame_indices[len(capture.frame_indices) // 2] if frame is None else frame
    if index not in capture.frame_indices:
        raise DiagnosticsError(
            f"frame {index}: the capture has frames {capture.frame_indices[0]}.."
            f"{capture.frame_indices[-1]}"
        )
    params = replace(params or ReconstructionParams(), volume=capture.volume, on_bad_view="drop")
    try:
        frame_set = capture.frame(index, on_unreadable="skip")
    except ReconstructionError as exc:
        raise DiagnosticsError(str(exc)) from None
    known = [c for c in frame_set.cameras if c.id in frame_set.images]
    dropped: dict[str, str] = {}
    notes: dict[str, str] = {}
    hull: VoxelField | None = None
    try:
        masks, sdfs = silhouettes_of(
            frame_set.images, frame_set.backgrounds, known, params, dropped
        )
        views = [SilhouetteView(c, sdfs[c.id]) for c in known if c.id in sdfs]
        hull = visual_hull(views, params.volume, params.hull)
        agreement = hull_agreement(hull, views, params.volume, ConsistencyParams())
        for cam_id in agreement.views_missing_trunk:
            notes[cam_id] = "misses trunk"
        verdict = (
            f"hull {agreement.height:.2f} m tall, {1000 * agreement.volume:.0f} L; the views "
            f"see {agreement.loose_height:.2f} m, {1000 * agreement.loose_volume:.0f} L; "
            f"{len(agreement.views_missing_trunk)} views miss the trunk"
        )
    except ReconstructionError as exc:
        masks = {}
        verdict = str(exc)
    for cam_id in dropped:
        notes[cam_id] = "dropped"
    sheet = contact_sheet(frame_set.images, masks, known, hull, notes=notes)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"frame_{index:06d}_views.png"
    if not cv2.imwrite(str(path), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR)):
        raise DiagnosticsError(f"{path}: could not write the picture")
    return DebugSheet(path=path, frame=index, verdict=verdict)
