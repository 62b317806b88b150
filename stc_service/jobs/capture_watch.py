"""What a recorded capture directory holds so far, read while it may still be recording.

The capture writer renames a frame set's folder ``frames/<frame:06d>`` into place only once
every image is written, and rewrites ``capture.json`` atomically after each one, so both
can be read at any time.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

from stc_service.jobs.errors import JobInputError

_FRAME_DIR = re.compile(r"^[0-9]{6}$")


class CaptureDirError(JobInputError):
    """Not a recorded capture directory (DESIGN.md, "Recorded capture directory")."""


@dataclass(frozen=True)
class CaptureState:
    """status : ``capturing`` | ``complete`` | ``interrupted`` | ``failed``; fps : trigger rate."""

    status: str
    fps: float

    @property
    def recording(self) -> bool:
        return self.status == "capturing"


def complete_frames(capture_dir: Path) -> list[int]:
    """Indices of the frame sets fully written so far, sorted."""
    frames = Path(capture_dir) / "frames"
    if not frames.is_dir():
        return []
    return sorted(int(p.name) for p in frames.iterdir() if p.is_dir() and _FRAME_DIR.match(p.name))


def capture_state(capture_dir: Path) -> CaptureState:
    """Status and fps from ``capture.json``; raises :class:`CaptureDirError` without one."""
    path = Path(capture_dir) / "capture.json"
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
        return CaptureState(status=str(meta.get("status", "complete")), fps=float(meta["fps"]))
    except FileNotFoundError:
        raise CaptureDirError(
            f"{capture_dir} is not a recorded capture directory (no capture.json); "
            "record one with `stc capture -o DIR`"
        ) from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise CaptureDirError(f"{path}: unreadable capture.json ({exc})") from None
