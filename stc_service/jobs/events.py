"""Progress events of the worker queue, delivered through a callback."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

JobEventKind = Literal[
    "submitted",  # a frame was queued
    "frame_done",  # a frame produced its skeleton
    "frame_error",  # a frame failed; ``message`` says where and why
    "sequence_started",  # every frame is in; alignment and temporal adjustment run
    "sequence_done",  # the skeleton files are written
    "failed",  # the sequence could not be finished; ``message`` says why
]


@dataclass(frozen=True)
class JobEvent:
    """One step of a job.

    kind : see :data:`JobEventKind`
    sequence : the job's name (a sequence id, or the capture folder's name)
    frame : the frame index, -1 for sequence-level events
    done, total : frames finished so far and frames known so far
    message : a frame's failure reason, or a sequence's summary
    stage : for ``frame_error``, the stage that failed
    """

    kind: JobEventKind
    sequence: str
    frame: int = -1
    done: int = 0
    total: int = 0
    message: str = ""
    stage: str = ""


EventCallback = Callable[[JobEvent], None]


def ignore_event(event: JobEvent) -> None:
    """The default callback: nothing is reported."""
