"""Run one capture: rig -> recorded capture directory, reporting progress as it goes.

The trigger loop pulls frame sets from the rig and hands them to the writer, which stores
them on its own thread (``capture.writer``): the loop never waits for the disk.
``on_progress`` is called on the trigger loop after each frame set is handed over (keep it
cheap: it runs between triggers); ``on_stored`` on the writer's thread once a frame set is
on disk and in the index (the moment a worker may read it).
"""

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
    """frames_done : frame sets triggered so far; elapsed_s : since the capture started."""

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
    on_stored: Callable[[FrameSet], None] | None = None,
    stop: threading.Event | None = None,
) -> CaptureSummary:
    """Capture ``n_frames`` frame sets into ``writer``.

    ``stop`` ends the capture early (status ``interrupted``; the frame sets already
    triggered are still written); an exception from the rig or the disk is recorded in the
    index (status ``failed``) and re-raised; in every case the directory holds only
    complete frame sets.
    """
    start = time.monotonic()
    grab_s = 0.0
    status, error = "complete", None
    writer.on_stored = on_stored
    done = 0
    frames = rig.capture(n_frames, fps)
    try:
        writer.write_backgrounds(rig.clean_plates())  # a full disk fails here: finish below
        t0 = time.monotonic()
        for frame_set in frames:
            grab_s += time.monotonic() - t0
            writer.write_frame_set(frame_set, rig.ground_truth(frame_set.trigger_index))
            done += 1
            if on_progress is not None:
                on_progress(CaptureProgress(done, n_frames, frame_set, time.monotonic() - start))
            if stop is not None and stop.is_set() and done < n_frames:
                status = "interrupted"
                break
            t0 = time.monotonic()
        triggered_s = time.monotonic() - start
    except KeyboardInterrupt:
        status = "interrupted"
        raise
    except Exception as exc:
        status, error = "failed", f"{type(exc).__name__}: {exc}"
        raise
    finally:
        frames.close()  # disarms the cameras now, not when the generator is collected
        meta = writer.finish(status, error)  # type: ignore[arg-type]
    if meta["status"] == "failed" and status != "failed":  # the writer failed
        raise RuntimeError(f"capture failed: {meta['error']}")
    elapsed = time.monotonic() - start
    complete = sum(1 for f in meta["frames"] if not f["missing"])
    return CaptureSummary(
        out_dir=writer.out_dir,
        status=status,
        frames_planned=n_frames,
        frames_written=int(meta["frame_count"]),
        complete_frame_sets=complete,
        missing_views=dict(meta["missing_views"]),
        flagged_frames=tuple(meta["flagged_frames"]),
        elapsed_s=elapsed,
        error=error,
        timings={"grab_render_s": grab_s, "write_s": writer.write_s, "trigger_s": triggered_s},
    )
