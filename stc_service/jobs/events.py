"""Progress events of the worker queue, delivered through a callback.

:class:`JobEvent` is the one event type from the queue to the service: the CLI draws its
progress bar from it, the service records it in the store and publishes it, as it is
(:meth:`JobEvent.to_json`), as the ``processing`` event of ``GET /events``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

from stc_service.skeleton.sequence import SkeletonSequence

JobEventKind = Literal[
    "submitted",  # a frame was queued
    "frame_done",  # a frame produced its skeleton (``message`` "reused": taken from disk)
    "frame_error",  # a frame failed; ``stage`` and ``message`` say where and why
    "sequence_started",  # every frame is in; alignment and temporal adjustment run
    "skeleton",  # the skeleton sequence of ``stage`` is written (``skeleton``)
    "timing",  # ``stage`` took ``seconds`` (``<stage>_per_frame``: the mean; ``elapsed``)
    "sequence_done",  # the skeleton files are written; ``message`` sums up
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
    stage : the stage that failed (``frame_error``), was timed (``timing``) or whose
        skeleton is ready (``skeleton``)
    seconds : for ``timing``
    skeleton : for ``skeleton``, the sequence itself (never sent on the wire)
    """

    kind: JobEventKind
    sequence: str
    frame: int = -1
    done: int = 0
    total: int = 0
    message: str = ""
    stage: str = ""
    seconds: float = 0.0
    skeleton: SkeletonSequence | None = field(default=None, repr=False, compare=False)

    def to_json(self) -> dict[str, Any]:
        """The event as the ``processing`` event's data: its fields, the sequence as ``id``,
        without the skeleton (fetched with ``GET /sequences/{id}/skeleton``)."""
        return {
            "id": self.sequence,
            "kind": self.kind,
            "frame": self.frame,
            "done": self.done,
            "total": self.total,
            "message": self.message,
            "stage": self.stage,
            "seconds": self.seconds,
        }


EventCallback = Callable[[JobEvent], None]


def ignore_event(event: JobEvent) -> None:
    """The default callback: nothing is reported."""
