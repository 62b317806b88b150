"""The narrow interface the service uses to process sequences on the worker queue.

The worker queue lives in ``stc_service.jobs``. It plugs in by providing
``stc_service.jobs.processor.create_processor(settings) -> Processor``; until that module
exists the service uses :class:`PendingProcessor`, which accepts nothing, and sequences
stay ``captured`` (clearly pending, never faked).
"""

from __future__ import annotations

import importlib
import importlib.util
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol, runtime_checkable

from stc_service.settings import Settings

log = logging.getLogger(__name__)

JOBS_PROCESSOR_MODULE = "stc_service.jobs.processor"

ProcessingEventKind = Literal["progress", "frame_error", "skeleton", "timing", "finished"]


@dataclass(frozen=True)
class ProcessingEvent:
    """What the worker queue reports about one sequence.

    kind progress    : ``stage`` advanced to ``done`` of ``total`` frames
    kind frame_error : frame ``frame_index`` failed in ``stage`` with ``message``
    kind skeleton    : the skeleton JSON of ``stage`` is ready in ``skeleton`` (a dict in
                       the DESIGN.md skeleton JSON form)
    kind timing      : ``stage`` took ``seconds``
    kind finished    : processing ended; ``ok`` says whether it succeeded, ``message`` why not
    """

    kind: ProcessingEventKind
    sequence_id: str
    stage: str = ""
    done: int = 0
    total: int = 0
    frame_index: int = -1
    message: str = ""
    seconds: float = 0.0
    ok: bool = True
    skeleton: dict[str, Any] | None = field(default=None, repr=False)


@dataclass(frozen=True)
class QueueCounts:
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


@runtime_checkable
class Processor(Protocol):
    """The worker queue as the service sees it. ``on_event`` may be called from any thread."""

    @property
    def available(self) -> bool:
        """False when nothing will process submitted sequences."""
        ...

    def submit(self, job: ProcessingJob, on_event: Callable[[ProcessingEvent], None]) -> None: ...

    def counts(self) -> QueueCounts: ...

    def close(self) -> None: ...


class PendingProcessor:
    """Used until the worker queue exists: nothing is processed, sequences stay ``captured``."""

    reason = (
        "processing is not available in this build (stc_service.jobs provides no processor); "
        "the sequence is kept as captured and will be processed once a worker queue is set up"
    )

    @property
    def available(self) -> bool:
        return False

    def submit(self, job: ProcessingJob, on_event: Callable[[ProcessingEvent], None]) -> None:
        return None

    def counts(self) -> QueueCounts:
        return QueueCounts()

    def close(self) -> None:
        return None


def create_processor(settings: Settings) -> Processor:
    """The worker queue's processor when ``stc_service.jobs`` provides one, else pending."""
    if importlib.util.find_spec(JOBS_PROCESSOR_MODULE) is None:
        log.warning(
            "no worker queue (%s missing): sequences stay 'captured'", JOBS_PROCESSOR_MODULE
        )
        return PendingProcessor()
    module = importlib.import_module(JOBS_PROCESSOR_MODULE)
    processor = module.create_processor(settings)
    if not isinstance(processor, Processor):
        raise TypeError(f"{JOBS_PROCESSOR_MODULE}.create_processor must return a Processor")
    return processor
