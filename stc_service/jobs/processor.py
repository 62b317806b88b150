"""The worker queue as the service sees it (``stc_service.jobs.protocol.Processor``).

``create_processor(settings)`` is what the API's lifespan calls. The Dask cluster starts on
the first submitted sequence (an API that only serves results never starts one); each
sequence is waited for on its own thread (a streamed one takes its frame sets as the capture
stores them, ``open_stream``), and what the queue reports is translated into
the service's ``ProcessingEvent``s. Results already on disk are reused, so a sequence
resumed after a restart only runs the frames that were not finished.
"""

from __future__ import annotations

import logging
import queue as thread_queue
import threading
from collections.abc import Callable
from typing import TypedDict

from stc_service.jobs.cluster import ClusterConfig
from stc_service.jobs.events import EventCallback, JobEvent
from stc_service.jobs.params import PipelineParams
from stc_service.jobs.protocol import FrameStream, ProcessingEvent, ProcessingJob, QueueCounts
from stc_service.jobs.queue import JobSummary, WorkerQueue
from stc_service.settings import Settings

log = logging.getLogger(__name__)

OnEvent = Callable[[ProcessingEvent], None]


def _translate(event: JobEvent, sequence_id: str, on_event: OnEvent) -> None:
    if event.kind in ("frame_done", "frame_error"):
        if event.kind == "frame_error":
            on_event(
                ProcessingEvent(
                    "frame_error",
                    sequence_id,
                    stage=event.stage,
                    frame_index=event.frame,
                    message=event.message,
                )
            )
        on_event(
            ProcessingEvent("progress", sequence_id, "frames", done=event.done, total=event.total)
        )
    elif event.kind == "sequence_started":
        on_event(ProcessingEvent("progress", sequence_id, "sequence", done=0, total=1))


def _report(summary: JobSummary, sequence_id: str, on_event: OnEvent) -> None:
    for stage, seconds in summary.seconds_by_stage().items():
        on_event(
            ProcessingEvent("timing", sequence_id, stage=f"{stage}_per_frame", seconds=seconds)
        )
    on_event(ProcessingEvent("timing", sequence_id, stage="elapsed", seconds=summary.elapsed_s))
    for stage, sequence in summary.sequences.items():
        on_event(ProcessingEvent("skeleton", sequence_id, stage=stage, skeleton=sequence.to_dict()))
    failed = len(summary.failed)
    if summary.ok:
        note = f"{summary.n_frames - failed}/{summary.n_frames} frames reconstructed"
        on_event(ProcessingEvent("progress", sequence_id, "sequence", done=1, total=1))
        on_event(ProcessingEvent("finished", sequence_id, ok=True, message=note))
    else:
        on_event(ProcessingEvent("finished", sequence_id, ok=False, message=summary.error))


class _JobOptions(TypedDict):
    """What every job of the service runs with (results on disk are reused)."""

    params: PipelineParams
    reuse_finished: bool
    name: str


class _Stream:
    """Frame indices handed over by the capture thread, drained by the job's thread."""

    def __init__(self) -> None:
        self._new: thread_queue.SimpleQueue[int] = thread_queue.SimpleQueue()
        self.closed = threading.Event()

    def add(self, index: int) -> None:
        self._new.put(index)

    def close(self) -> None:
        self.closed.set()

    def drain(self) -> list[int]:
        out = []
        while not self._new.empty():
            out.append(self._new.get())
        return out


class QueueProcessor:
    """Runs the service's sequences on a :class:`WorkerQueue`, one waiting thread each."""

    def __init__(self, config: ClusterConfig, params: PipelineParams | None = None) -> None:
        self.config = config
        # meshes go straight into the sequence's reconstruction/ folder, where the API reads them
        self.params = params or PipelineParams(mesh_folder=".")
        self._queue: WorkerQueue | None = None
        self._lock = threading.Lock()
        self._running: dict[str, threading.Thread] = {}
        self._closing = False

    @property
    def available(self) -> bool:
        return not self._closing

    def _ensure_queue(self) -> WorkerQueue:
        with self._lock:
            if self._queue is None:
                self._queue = WorkerQueue(self.config)
            return self._queue

    def submit(self, job: ProcessingJob, on_event: OnEvent) -> None:
        self._start(job, on_event, None)

    def open_stream(self, job: ProcessingJob, on_event: OnEvent) -> FrameStream:
        stream = _Stream()
        self._start(job, on_event, stream)
        return stream

    def _start(self, job: ProcessingJob, on_event: OnEvent, stream: _Stream | None) -> None:
        with self._lock:
            if job.sequence_id in self._running:
                log.info("sequence %s is already being processed", job.sequence_id)
                return
            thread = threading.Thread(
                target=self._run,
                args=(job, on_event, stream),
                name=f"stc-job-{job.sequence_id}",
                daemon=True,
            )
            self._running[job.sequence_id] = thread
        thread.start()

    def _run(self, job: ProcessingJob, on_event: OnEvent, stream: _Stream | None) -> None:
        sid = job.sequence_id
        try:
            queue = self._ensure_queue()

            def forward(event: JobEvent) -> None:
                _translate(event, sid, on_event)

            common = _JobOptions(params=self.params, reuse_finished=True, name=sid)
            if stream is not None and job.capture_dir is not None:
                summary = self._follow(queue, job, forward, stream)
            elif job.capture_dir is not None:
                summary = queue.process_capture(
                    job.capture_dir, job.output_dir, forward, frames=job.frame_indices, **common
                )
            elif job.mesh_dir is not None:
                summary = queue.process_meshes(
                    job.mesh_dir,
                    job.output_dir,
                    job.fps,
                    forward,
                    indices=job.frame_indices,
                    **common,
                )
            else:
                raise ValueError("a processing job needs a capture or a mesh directory")
            _report(summary, sid, on_event)
        except Exception as exc:  # noqa: BLE001 -- one sequence's failure must not stop others
            if self._closing:
                log.info("sequence %s: processing stopped by shutdown; it resumes on restart", sid)
            else:
                log.exception("sequence %s: processing failed", sid)
                on_event(ProcessingEvent("finished", sid, ok=False, message=f"{exc}"))
        finally:
            with self._lock:
                self._running.pop(sid, None)

    def _follow(
        self, queue: WorkerQueue, job: ProcessingJob, forward: EventCallback, stream: _Stream
    ) -> JobSummary:
        """Submit the stream's frame sets as they come, until it is closed."""
        assert job.capture_dir is not None
        sequence_job = queue.start_capture_job(
            job.capture_dir,
            job.output_dir,
            job.fps,
            self.params,
            forward,
            name=job.sequence_id,
            reuse_finished=True,
        )

        def refresh() -> bool:
            closed = stream.closed.is_set()  # before draining: no frame set is missed
            for index in stream.drain():
                sequence_job.submit(index)
            return closed

        return sequence_job.wait(refresh=refresh)

    def counts(self) -> QueueCounts:
        with self._lock:
            queue, running = self._queue, len(self._running)
        if queue is None:
            return QueueCounts(queued=0, running=running, workers=0)
        return QueueCounts(
            queued=queue.frames_pending(), running=running, workers=queue.worker_count()
        )

    def close(self) -> None:
        with self._lock:
            self._closing = True
            queue, self._queue = self._queue, None
        if queue is not None:
            queue.close()


def create_processor(settings: Settings) -> QueueProcessor:
    """The service's worker queue: ``settings.dask_scheduler`` or an embedded cluster."""
    return QueueProcessor(
        ClusterConfig(
            scheduler=settings.dask_scheduler,
            workers=settings.workers,
            dashboard=settings.dask_dashboard,
        ),
        PipelineParams(mesh_folder=".").with_strict_views(settings.strict_views),
    )
