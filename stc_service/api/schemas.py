"""Request and response models of the HTTP API (they are the OpenAPI schema)."""

from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from stc_service.capture.plan import frames_for
from stc_service.store import SequenceKind, SequenceRecord, SequenceStatus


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

    @classmethod
    def of(cls, r: SequenceRecord) -> SequenceSummary:
        return cls(
            id=r.id,
            kind=r.kind,
            status=r.status,
            action=r.action,
            fps=r.fps,
            frames_planned=r.n_frames_planned,
            frames_captured=r.n_frames_captured,
            created_at=r.created_at,
            updated_at=r.updated_at,
            skeleton_stages=list(r.skeleton_stages),
        )


class SequenceDetail(SequenceSummary):
    notes: str
    message: str
    progress: dict[str, StageProgress]
    timings: dict[str, float]
    missing_views: list[MissingViews]
    sync_flags: list[SyncFlags]
    frame_errors: list[FrameErrorOut]
    process_attempts: int

    @classmethod
    def of(cls, r: SequenceRecord) -> SequenceDetail:
        base = SequenceSummary.of(r).model_dump()
        return cls(
            **base,
            notes=r.notes,
            message=r.message,
            progress={
                k: StageProgress(done=v["done"], total=v["total"]) for k, v in r.progress.items()
            },
            timings=r.timings,
            missing_views=[
                MissingViews(frame=k, cameras=v) for k, v in sorted(r.missing_views.items())
            ],
            sync_flags=[SyncFlags(frame=k, flags=v) for k, v in sorted(r.sync_flags.items())],
            frame_errors=[
                FrameErrorOut(frame=e.frame_index, stage=e.stage, message=e.message)
                for e in r.frame_errors
            ],
            process_attempts=r.process_attempts,
        )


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


class CameraOut(BaseModel):
    id: str
    backend: str
    state: str
    model: str
    serial: str
    width: int
    height: int
    fps: float
    frames_grabbed: int
    frames_dropped: int
    last_frame_ns: int | None = Field(description="Device timestamp of the last frame.")
    last_frame_at: datetime | None = Field(description="Host time the last frame arrived.")
    last_error: str | None
    sync_flags: int = Field(
        default=0, description="Frame sets in which this camera was off the others' timestamps."
    )
    thumbnail_url: str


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
