"""The service's captures: one take at a time on a background thread (the rig is one
physical resource), each complete frame set handed to the worker queue as it lands.

The API starts a take (:meth:`CaptureController.start`) and observes it (``active``, the
events it publishes); the take itself is ``capture.session.run_capture`` into a
``capture.writer.CaptureWriter``. The controller reaches the rest of the service only
through the small interfaces below, so it imports nothing of ``stc_service.api``.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Literal, Protocol

import numpy as np

from drivers.recording import ImageFormat, complete_frames
from drivers.rig import FrameSet, Rig
from stc_service.capture.preview import LivePreview, PreviewSkeleton
from stc_service.capture.rig_holder import RigHolder
from stc_service.capture.session import CaptureProgress, run_capture
from stc_service.capture.writer import CaptureWriter
from stc_service.store import (
    SequenceKind,
    SequenceRecord,
    SequenceStatus,
    SequenceStore,
    StoredFrameSet,
)

log = logging.getLogger(__name__)
SNAPSHOT_WAIT_S = 5.0
STORE_EVERY_S = 0.5
"""How often the frame sets on disk reach the store during a take (a set with missing
views at once): each update rewrites the sequence's per-frame JSON, which grows with the
take, so at 15 fps per set it was the committer's largest cost after a few minutes."""

Publish = Callable[[Literal["capture", "preview"], dict[str, Any]], None]
"""(event type, payload) -> None: the service's event stream; callable from any thread."""


class FrameSink(Protocol):
    """Frame sets of a take that is still recording, on their way to the worker queue."""

    def add(self, index: int) -> None: ...

    def close(self) -> None:
        """No more frame sets: the sequence is finished once the queued ones are in."""
        ...


class Processing(Protocol):
    """The hand-off to the worker queue (``api.pipeline.ProcessingPipeline``)."""

    def open_stream(self, sequence_id: str) -> FrameSink | None:
        """A sink for the take's frame sets, or None when nothing processes them."""
        ...

    def close_stream(self, sequence_id: str, sink: FrameSink) -> None: ...

    def submit(self, sequence_id: str) -> bool: ...


class Previews(Protocol):
    """The status page's camera thumbnails (``api.thumbnails.ThumbnailCache``)."""

    def due(self) -> bool: ...

    def update(self, images: Mapping[str, np.ndarray], force: bool = False) -> None: ...


class CaptureBusyError(RuntimeError):
    """A capture (or a preview snapshot) is already using the rig."""

    def __init__(self, sequence_id: str | None) -> None:
        what = f"sequence {sequence_id} is being captured" if sequence_id else "the rig is busy"
        super().__init__(f"{what}; wait for it to finish (GET /events or GET /sequences/{{id}})")
        self.sequence_id = sequence_id


@dataclass
class ActiveCapture:
    sequence_id: str
    action: str
    frames_planned: int
    fps: float
    started: float
    frames_done: int = 0
    missing_total: int = 0


class CaptureController:
    def __init__(
        self,
        rig: RigHolder,
        store: SequenceStore,
        publish: Publish,
        processing: Processing,
        previews: Previews,
        live_preview: LivePreview | None = None,
        image_format: ImageFormat = "png",
    ) -> None:
        """live_preview : the quick skeleton of the newest frame set while a take runs
        (``capture.preview``); None: no preview.
        image_format : the image files a take records (``drivers.recording``)"""
        self.rig = rig
        self.store = store
        self.publish = publish
        self.processing = processing
        self.previews = previews
        self._busy = threading.Lock()
        self._stop = threading.Event()
        self._operator_stop = False
        self._thread: threading.Thread | None = None
        self.active: ActiveCapture | None = None
        self.captures_started = 0
        self.frame_sets_written = 0
        self.last_frame_at: dict[str, float] = {}
        """camera id -> host time (epoch s) of its last delivered frame."""
        self._unrecorded: list[StoredFrameSet] = []
        self._recorded_at = 0.0
        self.live_preview = live_preview
        self.image_format: ImageFormat = image_format
        if live_preview is not None:
            live_preview.on_skeleton = self._on_preview
        self.latest_preview: PreviewSkeleton | None = None
        """The newest preview skeleton (of the running or the last take)."""

    @property
    def busy(self) -> bool:
        """A capture or a preview snapshot holds the rig."""
        return self._busy.locked()

    @property
    def capturing(self) -> bool:
        """A capture (not a snapshot) is running."""
        return self.active is not None

    def start(self, *, action: str, n_frames: int, fps: float, notes: str) -> SequenceRecord:
        """Create the sequence and start capturing it; raises :class:`CaptureBusyError`."""
        # a preview snapshot holds the rig for one frame set: wait for it, not for a capture
        if self.active is not None or not self._busy.acquire(timeout=SNAPSHOT_WAIT_S):
            raise CaptureBusyError(self.active.sequence_id if self.active else None)
        try:
            record = self.store.create(
                kind=SequenceKind.CAPTURE,
                status=SequenceStatus.CAPTURING,
                fps=fps,
                frames_planned=n_frames,
                action=action,
                notes=notes,
            )
            self.active = ActiveCapture(record.id, action, n_frames, fps, time.monotonic())
            self._stop.clear()
            self._operator_stop = False
            self.captures_started += 1
            self._thread = threading.Thread(
                target=self._run,
                args=(record, n_frames, fps),
                name=f"capture-{record.id}",
                daemon=True,
            )
            self._thread.start()
        except BaseException:
            self.active = None
            self._busy.release()
            raise
        self.publish("capture", self._progress_payload("started"))
        return record

    def _run(self, record: SequenceRecord, n_frames: int, fps: float) -> None:
        sid = record.id
        sink: FrameSink | None = None
        self._unrecorded, self._recorded_at = [], time.monotonic()
        writer: CaptureWriter | None = None
        try:
            rig = self.rig.prepare(record.action)
            writer = CaptureWriter(
                self.store.files.capture_dir(sid),
                self.rig.config,
                fps=fps,
                frames_planned=n_frames,
                action=record.action,
                notes=record.notes,
                source=f"rig {self.rig.config.name}",
                image_format=self.image_format,
            )
            sink = self._open_sink(sid)
            self._begin_preview(sid, rig)
            summary = run_capture(
                rig,
                writer,
                n_frames,
                fps,
                on_progress=self._on_progress,
                on_stored=lambda frame_set: self._on_stored(sid, frame_set, sink),
                stop=self._stop,
            )
        except Exception as exc:  # the rig or the disk failed: record why, keep serving
            self._end_preview()
            log.exception("capture %s failed", sid)
            message = self.store.redact(str(exc))
            if writer is not None:  # failed before run_capture ended it: its files, threads
                with contextlib.suppress(Exception):
                    writer.finish("failed", message)
            try:  # the count agrees with the complete frame sets that reached the disk
                self._record_stored(sid)
                kept = complete_frames(self.store.files.capture_dir(sid))
                self.store.set_frames_captured(sid, len(kept))
                self.store.set_status(sid, SequenceStatus.FAILED, f"capture failed: {message}")
            except Exception:  # noqa: BLE001 - the store itself is failing; keep the thread alive
                log.exception("could not record the failure of capture %s", sid)
            self._finish("failed", message)
            if sink is not None:  # the frame sets already on disk are processed
                self.processing.close_stream(sid, sink)
            return
        self._record_stored(sid)
        self._end_preview()
        self.store.set_frames_captured(sid, summary.frames_written)
        self.store.set_timing(sid, "capture", summary.elapsed_s)
        stopped = summary.status == "interrupted" and self._operator_stop
        stop_note = (
            f"stopped by the operator after {summary.frames_written} of {n_frames} frame sets"
        )
        if stopped and summary.frames_written:
            self.store.set_status(
                sid, SequenceStatus.CAPTURED, f"{stop_note}; waiting for processing"
            )
        elif summary.status == "complete":
            self.store.set_status(sid, SequenceStatus.CAPTURED, "captured; waiting for processing")
        else:
            self.store.set_status(
                sid,
                SequenceStatus.INTERRUPTED,
                f"capture stopped after {summary.frames_written} of {n_frames} frame sets",
            )
        self._finish("stopped" if stopped else summary.status, stop_note if stopped else "")
        try:
            if sink is not None:
                self.processing.close_stream(sid, sink)
            elif summary.status == "complete" or (stopped and summary.frames_written):
                self.processing.submit(sid)  # notes why nothing processes it
        except Exception:  # noqa: BLE001 - a queue failure must not kill the capture thread
            log.exception("could not queue sequence %s for processing", sid)

    def _open_sink(self, sid: str) -> FrameSink | None:
        try:
            return self.processing.open_stream(sid)
        except Exception:  # noqa: BLE001 - the take is recorded even without a queue
            log.exception("sequence %s: frame sets cannot be streamed to the queue", sid)
            return None

    def _begin_preview(self, sid: str, rig: Rig) -> None:
        if self.live_preview is None:
            return
        self.latest_preview = None
        try:
            self.live_preview.begin(sid, self.rig.config, rig.clean_plates())
        except Exception:  # noqa: BLE001 - the take is recorded even without a preview
            log.exception("sequence %s: no live preview", sid)

    def _end_preview(self) -> None:
        if self.live_preview is not None:
            self.live_preview.end()

    def _on_preview(self, skeleton: PreviewSkeleton) -> None:
        """On the preview's feeder thread."""
        self.latest_preview = skeleton
        self.publish("preview", skeleton.payload())

    def _on_progress(self, progress: CaptureProgress) -> None:
        """On the trigger loop, between triggers: keep it cheap."""
        active = self.active
        frame_set: FrameSet | None = progress.last_frame_set
        if active is None or frame_set is None:
            return
        active.frames_done = progress.frames_done
        active.missing_total += len(frame_set.missing)
        if self.live_preview is not None:
            self.live_preview.offer(frame_set)
        now = time.time()
        for cam in frame_set.frames:
            self.last_frame_at[cam] = now
        payload = self._progress_payload("capturing")
        payload["missing"] = list(frame_set.missing)
        payload["flags"] = list(frame_set.flags)
        self.publish("capture", payload)

    def _on_stored(self, sid: str, frame_set: FrameSet, sink: FrameSink | None) -> None:
        """On the writer's thread, once the frame set is on disk and in the index."""
        self.frame_sets_written += 1
        self._unrecorded.append(
            StoredFrameSet(frame_set.trigger_index, frame_set.missing, frame_set.flags)
        )
        if frame_set.missing or time.monotonic() - self._recorded_at >= STORE_EVERY_S:
            self._record_stored(sid)
        if sink is not None:
            sink.add(frame_set.trigger_index)
        if self.previews.due():
            self.previews.update({c: f.image for c, f in frame_set.frames.items()})

    def _record_stored(self, sid: str) -> None:
        """The frame sets stored since the last call, into the store (the committer's
        thread during the take, the capture thread once the writer has finished)."""
        batch, self._unrecorded = self._unrecorded, []
        self._recorded_at = time.monotonic()
        if batch:
            self.store.record_frame_sets(sid, batch)

    def _progress_payload(self, phase: str) -> dict[str, object]:
        active = self.active
        if active is None:
            return {"phase": phase}
        return {
            "phase": phase,
            "id": active.sequence_id,
            "action": active.action,
            "done": active.frames_done,
            "total": active.frames_planned,
            "fps": active.fps,
            "missing_views": active.missing_total,
            "elapsed_s": round(time.monotonic() - active.started, 3),
        }

    def _finish(self, phase: str, message: str) -> None:
        payload = self._progress_payload(phase)
        payload["message"] = message
        self.publish("capture", payload)
        self.active = None
        self._busy.release()

    def snapshot(self) -> None:
        """Fill the thumbnail cache with one frame set, when no capture is running."""
        if not self._busy.acquire(blocking=False):
            raise CaptureBusyError(self.active.sequence_id if self.active else None)
        try:
            for frame_set in self.rig.rig.capture(1):
                self.previews.update({c: f.image for c, f in frame_set.frames.items()}, True)
        finally:
            self._busy.release()

    def wait_idle(self, timeout_s: float) -> bool:
        """Wait until no capture or snapshot holds the rig; False on timeout."""
        if self._busy.acquire(timeout=timeout_s):
            self._busy.release()
            return True
        return False

    def stop_by_operator(self, timeout_s: float = 10.0) -> str | None:
        """End the running capture after its current frame set (its complete frame sets are
        kept and processed); returns its sequence id, None when none was running."""
        active = self.active
        if active is None:
            return None
        self._operator_stop = True
        self.stop(timeout_s)
        return active.sequence_id

    def stop(self, timeout_s: float = 10.0) -> None:
        """Ask a running capture to stop after its current frame set, and wait for it."""
        self._stop.set()
        thread = self._thread
        if thread is not None and thread.is_alive():
            thread.join(timeout_s)
