"""Run one capture: rig -> recorded capture directory, reporting progress as it goes."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from drivers.rig import FrameSet, Rig
from stc_service.capture.writer import CaptureWriter


@dataclass(frozen=True)
class CaptureProgress:
    frames_done: int
    frames_planned: int
    last_frame_set: FrameSet | None
    elapsed_s: float


@dataclass(frozen=True)
class CaptureSummary:
    out_dir: Path
    status: str
    frames_planned: int
    frames_written: int
    complete_frame_sets: int
    missing_views: dict[str, int]
    flagged_frames: tuple[int, ...]
    elapsed_s: float
    error: str | None = None
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def frame_sets_per_s(self) -> float:
        return self.frames_written / self.elapsed_s if self.elapsed_s > 0 else 0.0


def run_capture(
    rig: Rig,
    writer: CaptureWriter,
    n_frames: int,
    fps: float,
    *,
    on_progress: Callable[[CaptureProgress], None] | None = None,
    stop: threading.Event | None = None,
) -> CaptureSummary:
    """Capture ``n_frames`` frame sets into ``writer``.

    ``stop`` ends the capture early (status ``interrupted``); an exception from the rig or
    the disk is recorded in ``capture.json`` (status ``failed``) and re-raised; in every
    case the directory holds only complete frame sets.
    """
    start = time.monotonic()
    grab_s = write_s = 0.0
    status, error = "complete", None
    writer.write_backgrounds(rig.clean_plates())
    done = 0
    try:
        frames = rig.capture(n_frames, fps)
        t0 = time.monotonic()
        for frame_set in frames:
            t1 = time.monotonic()
            grab_s += t1 - t0
            writer.write_frame_set(frame_set, rig.ground_truth(frame_set.trigger_index))
            t0 = time.monotonic()
            write_s += t0 - t1
            done += 1
            if on_progress is not None:
                on_progress(CaptureProgress(done, n_frames, frame_set, t0 - start))
            if stop is not None and stop.is_set() and done < n_frames:
                status = "interrupted"
                frames.close()
                break
    except KeyboardInterrupt:
        status = "interrupted"
        raise
    except Exception as exc:
        status, error = "failed", f"{type(exc).__name__}: {exc}"
        raise
    finally:
        meta = writer.finish(status, error)  # type: ignore[arg-type]
    elapsed = time.monotonic() - start
    complete = sum(1 for f in meta["frames"] if not f["missing"])
    return CaptureSummary(
        out_dir=writer.out_dir,
        status=status,
        frames_planned=n_frames,
        frames_written=done,
        complete_frame_sets=complete,
        missing_views=dict(meta["missing_views"]),
        flagged_frames=tuple(meta["flagged_frames"]),
        elapsed_s=elapsed,
        error=error,
        timings={"grab_render_s": grab_s, "write_s": write_s},
    )
