"""The worker queue as the service sees it (``stc_service.jobs.protocol.Processor``).

``create_processor(settings)`` is what the API's lifespan calls. The Dask cluster starts on
the first submitted sequence (an API that only serves results never starts one); each
sequence is waited for on its own thread (a streamed one takes its frame sets as the capture
stores them, ``open_stream``), and the queue's ``JobEvent``s go to the service's callback
as they are. Results already on disk are reused, so a sequence resumed after a restart
only runs the frames that were not finished.
"""

from __future__ import annotations

import logging
import queue as thread_queue
import threading
from typing import TypedDict

from stc_service.jobs.cluster import ClusterConfig
from stc_service.jobs.events import EventCallback, JobEvent
from stc_service.jobs.params import PipelineParams
from stc_service.jobs.protocol import FrameStream, ProcessingJob, QueueCounts
from stc_service.jobs.queue import JobSummary, SequenceJob, WorkerQueue
from stc_service.reconstruction.pipeline import fast_params
from stc_service.settings import Settings

log = logging.getLogger(__name__)


class _JobOptions(TypedDict):
    """What every job of the service runs with (results on disk are reused)."""

    params: PipelineParams
    reuse_finished: bool
    name: str


class _Stream:
    """Frame indices handed over by the capture thread, submitted by the job's thread (once
    the cluster is up); ``waiting`` counts those not submitted yet.

    ``handover`` is held while a frame set moves from ``waiting`` to the cluster, and by
    whoever counts both, so a frame set is never counted twice (or not at all) mid-move."""

    def __init__(self, handover: threading.Lock) -> None:
        self._new: thread_queue.SimpleQueue[int] = thread_queue.SimpleQueue()
        self._lock = handover
        self.waiting = 0
        self.closed = threading.Event()

    def add(self, index: int) -> None:
        with self._lock:
            self.waiting += 1
        self._new.put(index)

    def close(self) -> None:
        self.closed.set()

    def submit_to(self, job: SequenceJob) -> None:
        """Submit every frame set added so far to ``job``."""
        while not self._new.empty():
            index = self._new.get()
            with self._lock:
                job.submit(index)
                self.waiting -= 1


class QueueProcessor:
    """Runs the service's sequences on a :class:`WorkerQueue`, one waiting thread each."""

    def __init__(self, config: ClusterConfig, params: PipelineParams | None = None) -> None:
        self.config = config
        # meshes go straight into the sequence's reconstruction/ folder, where the API reads them
        self.params = params or PipelineParams(mesh_folder=".")
        self._queue: WorkerQueue | None = None
        self._lock = threading.Lock()
        self._running: dict[str, threading.Thread] = {}
        self._streams: dict[str, _Stream] = {}
        self._handover = threading.Lock()
        self._closing = False

    @property
    def available(self) -> bool:
        return not self._closing

    def _ensure_queue(self) -> WorkerQueue:
        with self._lock:
            if self._queue is None:
                self._queue = WorkerQueue(self.config)
            return self._queue

    def submit(self, job: ProcessingJob, on_event: EventCallback) -> None:
        self._start(job, on_event, None)

    def open_stream(self, job: ProcessingJob, on_event: EventCallback) -> FrameStream:
        stream = _Stream(self._handover)
        self._start(job, on_event, stream)
        return stream

    def _start(self, job: ProcessingJob, on_event: EventCallback, stream: _Stream | None) -> None:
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
            if stream is not None:
                self._streams[job.sequence_id] = stream
        thread.start()

    def _run(self, job: ProcessingJob, on_event: EventCallback, stream: _Stream | None) -> None:
        sid = job.sequence_id
        try:
            queue = self._ensure_queue()
            common = _JobOptions(params=self.params, reuse_finished=True, name=sid)
            if stream is not None and job.capture_dir is not None:
                self._follow(queue, job, on_event, stream)
            elif job.capture_dir is not None:
                queue.process_capture(
                    job.capture_dir, job.output_dir, on_event, frames=job.frame_indices, **common
                )
            elif job.mesh_dir is not None:
                queue.process_meshes(
                    job.mesh_dir,
                    job.output_dir,
                    job.fps,
                    on_event,
                    indices=job.frame_indices,
                    **common,
                )
            else:
                raise ValueError("a processing job needs a capture or a mesh directory")
        except Exception as exc:  # noqa: BLE001 -- one sequence's failure must not stop others
            if self._closing:
                log.info("sequence %s: processing stopped by shutdown; it resumes on restart", sid)
            else:
                log.exception("sequence %s: processing failed", sid)
                on_event(JobEvent("failed", sid, message=f"{exc}"))
        finally:
            with self._lock:
                self._running.pop(sid, None)
                self._streams.pop(sid, None)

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
            stream.submit_to(sequence_job)
            return closed

        return sequence_job.wait(refresh=refresh)

    def counts(self) -> QueueCounts:
        with self._lock:
            queue, running = self._queue, len(self._running)
            streams = list(self._streams.values())
        with self._handover:
            waiting = sum(stream.waiting for stream in streams)
            on_cluster = queue.frames_pending() if queue is not None else 0
        workers = queue.worker_count() if queue is not None else 0
        return QueueCounts(self.available, waiting + on_cluster, running, workers)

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
        PipelineParams(
            mesh_folder=".",
            reconstruction=fast_params() if settings.reconstruction == "fast" else None,
        ).with_strict_views(settings.strict_views),
    )
