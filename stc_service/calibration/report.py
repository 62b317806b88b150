"""What a calibration reports: per camera its reprojection RMS, its board sightings, and the
cameras it could not calibrate with the reason."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Literal

CameraStatus = Literal["calibrated", "failed"]


@dataclass(frozen=True)
class CameraReport:
    """sightings : board views detected; used : those in the final bundle adjustment;
    rms_px : reprojection RMS over the used corners (NaN where failed)."""

    camera_id: str
    status: CameraStatus
    sightings: int
    used: int
    corners: int
    rms_px: float
    intrinsics_rms_px: float = math.nan
    reason: str = ""


@dataclass(frozen=True)
class CalibrationReport:
    method: str
    cameras: tuple[CameraReport, ...]
    frames: int
    """Frames (board poses) that entered the bundle adjustment."""
    rms_px: float
    """Over every used corner of every calibrated camera."""
    floor_frame: int | None = None
    floor_cameras: int = 0
    """Cameras that saw the floor board (they anchor the world frame)."""
    notes: tuple[str, ...] = ()

    @property
    def calibrated(self) -> tuple[CameraReport, ...]:
        return tuple(c for c in self.cameras if c.status == "calibrated")

    @property
    def failed(self) -> tuple[CameraReport, ...]:
        return tuple(c for c in self.cameras if c.status == "failed")

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["cameras"] = [
            {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in c.items()}
            for c in out["cameras"]
        ]
        return out


def format_report(report: CalibrationReport) -> list[str]:
    """The lines the CLI prints: a summary, one line per camera, then the failures."""
    lines = [
        f"{report.method}: {len(report.calibrated)} of {len(report.cameras)} cameras calibrated, "
        f"reprojection RMS {report.rms_px:.3f} px over {report.frames} board poses"
        + (
            f"; world frame from frame {report.floor_frame} ({report.floor_cameras} cameras)"
            if report.floor_frame is not None
            else ""
        )
    ]
    lines.append(f"  {'camera':<12} {'sightings':>9} {'used':>5} {'corners':>7} {'RMS px':>7}")
    for cam in report.cameras:
        rms = "-" if math.isnan(cam.rms_px) else f"{cam.rms_px:.3f}"
        lines.append(
            f"  {cam.camera_id:<12} {cam.sightings:>9} {cam.used:>5} {cam.corners:>7} {rms:>7}"
        )
    for cam in report.failed:
        lines.append(f"  NOT CALIBRATED {cam.camera_id}: {cam.reason}")
    lines.extend(f"  note: {note}" for note in report.notes)
    return lines
