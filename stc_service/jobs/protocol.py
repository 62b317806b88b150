"""The narrow interface between the service and the worker queue.

The service (``stc_service.api``) submits :class:`ProcessingJob` s to a :class:`Processor`
and hears back through the queue's own ``jobs.events.JobEvent`` s;
``stc_service.jobs.processor`` is the Dask implementation, :class:`PendingProcessor` the
switched-off one.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

from stc_service.jobs.events import EventCallback


@dataclass(frozen=True)
class QueueCounts:
    """The worker queue now (the API's ``QueueOut`` has the same fields).

    available : whether submitted sequences are processed
    queued : frames handed to the queue whose outcome is not in yet (waiting for the
        cluster, on it, or running)
    running : sequences being processed; workers : workers of the cluster
    """

    available: bool = False
    queued: int = 0
    running: int = 0
    workers: int = 0


@dataclass(frozen=True)
class ProcessingJob:
    """One sequence to process.

    capture_dir : the recorded capture directory (images), or None for a mesh sequence
    mesh_dir : imported per-frame meshes ``<frame:06d>.ply``, or None
    output_dir : where the worker may write per-frame meshes (``reconstruction/``)
    frame_indices : the frames to process (complete frame sets of an interrupted capture)
    """

    sequence_id: str
    capture_dir: Path | None
    mesh_dir: Path | None
    output_dir: Path
    fps: float
    frame_indices: tuple[int, ...]


class FrameStream(Protocol):
    """The frame sets of a sequence still being recorded, fed to the queue as they land."""

    def add(self, index: int) -> None:
        """Queue frame set ``index`` (on disk and in the capture's index); returns at once."""
        ...

    def close(self) -> None:
        """No more frame sets: the sequence task runs once every queued frame is in."""
        ...


@runtime_checkable
class Processor(Protocol):
    """The worker queue as the service sees it. ``on_event`` may be called from any thread."""

    @property
    def available(self) -> bool:
        """False when nothing will process submitted sequences."""
        ...

    def submit(self, job: ProcessingJob, on_event: EventCallback) -> None: ...

    def open_stream(self, job: ProcessingJob, on_event: EventCallback) -> FrameStream:
        """Start ``job`` with no frames yet (``job.frame_indices`` is ignored)."""
        ...

    def counts(self) -> QueueCounts: ...

    def close(self) -> None: ...


class PendingProcessor:
    """Processing switched off: nothing is processed, sequences stay ``captured``."""

    reason = (
        "processing is switched off in this service; the sequence is kept as captured "
        "and is processed once the service runs with a worker queue"
    )

    @property
    def available(self) -> bool:
        return False

    def submit(self, job: ProcessingJob, on_event: EventCallback) -> None:
        return None

    def open_stream(self, job: ProcessingJob, on_event: EventCallback) -> FrameStream:
        raise RuntimeError(self.reason)

    def counts(self) -> QueueCounts:
        return QueueCounts(available=False)

    def close(self) -> None:
        return None
