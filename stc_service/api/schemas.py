"""Request and response models of the HTTP API (they are the OpenAPI schema)."""

from __future__ import annotations

from collections.abc import Mapping
from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, computed_field, model_validator

from drivers.rig import CameraStatus
from stc_service.capture.plan import frames_for
from stc_service.store import SequenceKind, SequenceStatus
from stc_service.store.repository import LISTED_FRAME_SETS


class ErrorResponse(BaseModel):
    detail: str = Field(description="What went wrong and what to do about it.")


class ValidationErrorResponse(BaseModel):
    """422: the request is not valid; ``detail`` is a reason, or pydantic's list of them."""

    detail: str | list[dict[str, Any]]


MIN_FPS = 0.1
"""The slowest frame rate accepted anywhere (a rate near zero overflows every duration)."""


class _CaptureCommon(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    action: str = Field(
        default="arm-stretch",
        min_length=1,
        max_length=64,
        pattern=r"^[A-Za-z0-9_.-]+$",
        description="On the simulated rig the motion to perform; on a real rig a label.",
    )
    fps: float | None = Field(default=None, ge=MIN_FPS, le=1000, description="Default: the rig's.")
    notes: str = Field(default="", max_length=2000)

    @model_validator(mode="before")
    @classmethod
    def _one_duration(cls, data: Any) -> Any:
        if isinstance(data, dict) and ("seconds" in data) == ("frames" in data):
            raise ValueError("give exactly one of 'seconds' or 'frames'")
        return data


class CaptureFrames(_CaptureCommon):
    """Record ``frames`` frame sets."""

    frames: int = Field(ge=1, le=1_000_000)

    def n_frames(self, fps: float) -> int:
        return frames_for(fps, frames=self.frames)


class CaptureSeconds(_CaptureCommon):
    """Record ``seconds`` at ``fps``."""

    seconds: float = Field(gt=0, le=3600)

    def n_frames(self, fps: float) -> int:
        return frames_for(fps, seconds=self.seconds)


CaptureRequest = CaptureFrames | CaptureSeconds
"""Record ``seconds`` or ``frames`` of ``action`` at ``fps`` (exactly one of the two)."""


class CaptureAccepted(BaseModel):
    sequence_id: str
    status: SequenceStatus
    action: str
    frames: int
    fps: float
    sequence_url: str
    skeleton_url: str


class CaptureStopped(BaseModel):
    """The capture ended early; ``frames`` complete frame sets were kept."""

    sequence_id: str
    status: SequenceStatus
    frames: int
    frames_planned: int
    message: str


class StageProgress(BaseModel):
    done: int
    total: int


class MissingViews(BaseModel):
    frame: int
    cameras: list[str]


class SyncFlags(BaseModel):
    frame: int
    flags: list[str]


class FrameErrorOut(BaseModel):
    frame: int
    stage: str
    message: str


class SequenceSummary(BaseModel):
    """A sequence in a list. Built from the store's record, whose fields have the same
    names: ``SequenceSummary.model_validate(record, from_attributes=True)``."""

    id: str
    kind: SequenceKind
    status: SequenceStatus
    action: str
    fps: float
    frames_planned: int
    frames_captured: int
    created_at: datetime
    updated_at: datetime
    skeleton_stages: list[str]


def _by_frame(field: str) -> Any:
    """A validator taking the record's ``{frame: values}`` as ``[{frame, <field>: values}]``."""

    def validate(value: Any) -> Any:
        if isinstance(value, Mapping):
            return [{"frame": k, field: v} for k, v in sorted(value.items())]
        return value

    return validate


class SequenceDetail(SequenceSummary):
    """One sequence: ``SequenceDetail.model_validate(record, from_attributes=True)``."""

    notes: str
    message: str
    progress: dict[str, StageProgress]
    timings: dict[str, float]
    frames_missing_views: int = Field(description="Frame sets with at least one view missing")
    frames_flagged: int = Field(description="Frame sets with a synchronisation flag")
    missing_views: Annotated[list[MissingViews], BeforeValidator(_by_frame("cameras"))] = Field(
        description=f"The first {LISTED_FRAME_SETS} frame sets with missing views; all: GET "
        ".../frame-sets"
    )
    sync_flags: Annotated[list[SyncFlags], BeforeValidator(_by_frame("flags"))] = Field(
        description=f"The first {LISTED_FRAME_SETS} flagged frame sets; all: GET .../frame-sets"
    )
    frame_errors: list[FrameErrorOut]
    process_attempts: int


class ProblemFrameSet(BaseModel):
    """A recorded frame set with missing views or synchronisation flags."""

    frame: int
    missing: list[str]
    flags: list[str]


class ProblemFrameSetPage(BaseModel):
    items: list[ProblemFrameSet]
    total: int
    offset: int
    limit: int


class SequencePage(BaseModel):
    items: list[SequenceSummary]
    total: int
    offset: int
    limit: int


class SkeletonPending(BaseModel):
    """The skeleton is not ready yet (202)."""

    sequence_id: str
    status: SequenceStatus
    stage: str
    progress: dict[str, StageProgress]
    message: str


class ProcessAccepted(BaseModel):
    sequence_id: str
    status: SequenceStatus


class ImportAccepted(BaseModel):
    sequence_id: str
    kind: SequenceKind
    status: SequenceStatus
    frames: int
    fps: float


class CameraOut(CameraStatus):
    """A camera as ``GET /rig`` gives it: ``drivers.rig.CameraStatus`` (its fields, by the
    same names) plus what the service knows."""

    last_frame_at: datetime | None = Field(
        default=None, description="Host time the last frame arrived."
    )

    @computed_field  # type: ignore[prop-decorator]
    @property
    def thumbnail_url(self) -> str:
        return f"/rig/cameras/{self.id}/thumbnail"


class RigOut(BaseModel):
    name: str
    simulated: bool
    trigger_source: str
    fps: float
    capturing: bool
    active_sequence: str | None
    actions: list[str] | None = Field(description="The motions a simulated rig can perform.")
    cameras: list[CameraOut]


class PreviewOut(BaseModel):
    """The newest live preview skeleton (``capture.preview``: a quick path, not the take's
    processed skeleton)."""

    id: str = Field(description="The sequence being (or last) captured.")
    index: int = Field(description="Trigger index of the frame set it was made from.")
    joints: list[list[float] | None] = Field(
        description="20 joints, world metres; null: not found."
    )
    captured_at: float = Field(description="Host time (epoch s) the frame set was captured.")
    published_at: float = Field(description="Host time (epoch s) the skeleton was ready.")
    age_s: float = Field(description="From the frame set's capture to this response, seconds.")
    compute_s: float = Field(description="Seconds the preview worker spent on it.")
    skipped: int = Field(description="Frame sets of the take not previewed (worker busy).")
    capturing: bool = Field(description="The take is still recording.")


class QueueOut(BaseModel):
    available: bool
    queued: int
    running: int
    workers: int


class Health(BaseModel):
    status: Literal["ok", "degraded"]
    rig_open: bool
    capturing: bool
    processing_available: bool
    event_clients: int
