"""The worker queue as the service opens it (the interface lives in ``stc_service.jobs``)."""

from __future__ import annotations

from stc_service.jobs.protocol import (
    PendingProcessor,
    ProcessingEvent,
    ProcessingEventKind,
    ProcessingJob,
    Processor,
    QueueCounts,
)
from stc_service.settings import Settings

__all__ = [
    "PendingProcessor",
    "ProcessingEvent",
    "ProcessingEventKind",
    "ProcessingJob",
    "Processor",
    "QueueCounts",
    "create_processor",
]


def create_processor(settings: Settings) -> Processor:
    """The Dask worker queue: ``settings.dask_scheduler`` or an embedded cluster."""
    from stc_service.jobs.processor import create_processor as create_queue_processor

    return create_queue_processor(settings)
