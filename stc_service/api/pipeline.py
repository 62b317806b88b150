"""The one adapter between the service and the worker queue: hands sequences (or a take's
frame sets as they land) to a ``jobs.protocol.Processor`` and records what it reports in the
store and on the event stream."""

from __future__ import annotations

import logging

from pydantic import ValidationError

from drivers.recording import complete_frames
from stc_service.api.events import EventBus
from stc_service.api.metrics import observe_stage_seconds
from stc_service.api.schemas import QueueOut
from stc_service.jobs.events import JobEvent
from stc_service.jobs.protocol import FrameStream, PendingProcessor, ProcessingJob, Processor
from stc_service.store import SequenceKind, SequenceStatus, SequenceStore

log = logging.getLogger(__name__)

PROCESSABLE = (
    SequenceStatus.CAPTURED,
    SequenceStatus.INTERRUPTED,
    SequenceStatus.PROCESSING,
    SequenceStatus.FAILED,
    SequenceStatus.DONE,
)


class ProcessingUnavailableError(RuntimeError):
    """There is no worker queue to process sequences with."""


class NotProcessableError(RuntimeError):
    """The sequence cannot be processed in its current status."""


class ProcessingPipeline:
    def __init__(self, store: SequenceStore, processor: Processor, bus: EventBus) -> None:
        self.store = store
        self.processor = processor
        self.bus = bus

    @property
    def available(self) -> bool:
        return self.processor.available

    def queue_snapshot(self) -> QueueOut:
        """The worker queue now: the one snapshot, for ``GET /events`` (the ``hello`` and
        ``queue`` events) and the metrics."""
        return QueueOut.model_validate(self.processor.counts(), from_attributes=True)

    def job_for(self, sequence_id: str) -> ProcessingJob:
        record = self.store.get(sequence_id)
        files = self.store.files
        if record.kind is SequenceKind.IMPORTED_MESHES:
            mesh_dir = files.mesh_dir(sequence_id)
            frames = tuple(sorted(int(p.stem) for p in mesh_dir.glob("*.ply")))
            capture_dir = None
        else:
            capture_dir = files.capture_dir(sequence_id)
            frames = tuple(complete_frames(capture_dir))
            mesh_dir = None
        return ProcessingJob(
            sequence_id=sequence_id,
            capture_dir=capture_dir,
            mesh_dir=mesh_dir,
            output_dir=files.reconstruction_dir(sequence_id),
            fps=record.fps,
            frame_indices=frames,
        )

    def submit(self, sequence_id: str) -> bool:
        """Queue a sequence; returns False (status unchanged, reason noted) without a queue."""
        record = self.store.get(sequence_id)
        if record.status not in PROCESSABLE:
            raise NotProcessableError(
                f"sequence {sequence_id} is {record.status.value}; only captured, interrupted, "
                "failed or done sequences can be processed"
            )
        if not self.available:
            self.store.set_status(sequence_id, record.status, PendingProcessor.reason)
            return False
        job = self.job_for(sequence_id)
        self.store.set_status(sequence_id, SequenceStatus.PROCESSING, "queued for processing")
        self.bus.publish("sequence", {"id": sequence_id, "status": "processing"})
        self.processor.submit(job, self.on_event)
        return True

    def open_stream(self, sequence_id: str) -> FrameStream | None:
        """Start processing a take that is still recording; its frame sets are added to the
        returned stream as they land. None when there is no worker queue."""
        if not self.available:
            return None
        job = self.job_for(sequence_id)
        return self.processor.open_stream(job, self.on_event)

    def close_stream(self, sequence_id: str, stream: FrameStream) -> None:
        """The take ended: the sequence is processing until its last frames are in."""
        self.store.set_status(sequence_id, SequenceStatus.PROCESSING, "processing")
        self.bus.publish("sequence", {"id": sequence_id, "status": "processing"})
        stream.close()

    def resume(self, sequence_ids: tuple[str, ...]) -> None:
        """Queue again the sequences whose processing a previous run did not finish."""
        for sequence_id in sequence_ids:
            if not self.available:
                self.store.set_status(sequence_id, SequenceStatus.CAPTURED, PendingProcessor.reason)
                continue
            self.processor.submit(self.job_for(sequence_id), self.on_event)

    def on_event(self, event: JobEvent) -> None:
        """Called by the worker queue, from any thread: the event is recorded in the store
        and published, as it is, as the ``processing`` event."""
        sid = event.sequence
        try:
            self._record(event)
        except (ValidationError, ValueError, LookupError) as exc:
            log.error("processing event for %s could not be recorded: %s", sid, exc)
            self.store.set_status(sid, SequenceStatus.FAILED, f"invalid processing result: {exc}")
            self.bus.publish("sequence", {"id": sid, "status": "failed"})
            return
        self.bus.publish("processing", event.to_json())

    def _record(self, event: JobEvent) -> None:
        sid = event.sequence
        if event.kind in ("frame_done", "frame_error"):
            if event.kind == "frame_error":
                self.store.add_frame_error(sid, event.frame, event.stage, event.message)
            self.store.set_progress(sid, "frames", event.done, event.total)
        elif event.kind == "sequence_started":
            self.store.set_progress(sid, "sequence", 0, 1)
        elif event.kind == "timing":
            self.store.set_timing(sid, event.stage, event.seconds)
            if event.stage.endswith("_per_frame"):
                observe_stage_seconds(event.stage, event.seconds)
        elif event.kind == "skeleton":
            if event.skeleton is None:
                raise ValueError("a skeleton event without a skeleton")
            self.store.save_skeleton(sid, event.skeleton)
        elif event.kind in ("sequence_done", "failed"):
            if event.kind == "sequence_done":
                self.store.set_progress(sid, "sequence", 1, 1)
            status = SequenceStatus.DONE if event.kind == "sequence_done" else SequenceStatus.FAILED
            self.store.set_status(sid, status, event.message)
            self.bus.publish("sequence", {"id": sid, "status": status.value})
