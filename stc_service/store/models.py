"""ORM tables of the store (SQLAlchemy 2.0 style): sequences, the frame sets with a problem,
and the per-frame processing errors."""

from __future__ import annotations

import enum
from datetime import datetime
from typing import Any

from sqlalchemy import JSON, DateTime, Float, ForeignKey, Integer, String, Text
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship


class SequenceStatus(str, enum.Enum):
    """Life cycle of a sequence.

    capturing -> captured -> processing -> done | failed; capturing -> interrupted (the
    service died mid-capture: complete frame sets are kept and processable); any -> deleted.
    """

    CAPTURING = "capturing"
    CAPTURED = "captured"
    INTERRUPTED = "interrupted"
    PROCESSING = "processing"
    DONE = "done"
    FAILED = "failed"
    DELETED = "deleted"


class SequenceKind(str, enum.Enum):
    CAPTURE = "capture"
    """Recorded by this service's rig."""
    IMPORTED_CAPTURE = "imported_capture"
    """A capture directory uploaded as an archive."""
    IMPORTED_MESHES = "imported_meshes"
    """A mesh sequence (one .ply/.obj per frame) uploaded as an archive."""


class Base(DeclarativeBase):
    pass


class SequenceRow(Base):
    """One sequence. The attributes have the names of the record
    (``repository.SequenceRecord``) and of the API's models; a column named otherwise
    keeps its name in the database (``frames_planned`` is ``n_frames_planned``), so the
    migrations stay as they are."""

    __tablename__ = "sequences"

    id: Mapped[str] = mapped_column(String(40), primary_key=True)
    kind: Mapped[str] = mapped_column(String(24))
    status: Mapped[str] = mapped_column(String(16), index=True)
    action: Mapped[str] = mapped_column(String(64), default="")
    notes: Mapped[str] = mapped_column(Text, default="")
    fps: Mapped[float] = mapped_column(Float)
    frames_planned: Mapped[int] = mapped_column("n_frames_planned", Integer, default=0)
    frames_captured: Mapped[int] = mapped_column("n_frames_captured", Integer, default=0)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), index=True)
    updated_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    message: Mapped[str] = mapped_column(Text, default="")
    """Why the sequence is in its status (the failure reason, the interruption, ...)."""
    progress: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    """stage name -> {"done": int, "total": int}."""
    timings: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    """stage name -> seconds."""
    frames_missing_views: Mapped[int] = mapped_column(Integer, default=0)
    """Recorded frame sets with at least one view missing (their rows: ``FrameSetRow``)."""
    frames_flagged: Mapped[int] = mapped_column(Integer, default=0)
    """Recorded frame sets with a synchronisation flag."""
    skeleton_stages: Mapped[list[str]] = mapped_column(JSON, default=list)
    """Stages whose skeleton JSON is stored (initial, aligned, final, truth)."""
    process_attempts: Mapped[int] = mapped_column(Integer, default=0)

    frame_errors: Mapped[list[FrameErrorRow]] = relationship(
        back_populates="sequence", cascade="all, delete-orphan", order_by="FrameErrorRow.id"
    )


class FrameSetRow(Base):
    """A recorded frame set with a problem: the views it misses and its synchronisation
    flags. A row per set, so recording one more set costs the same however long the take."""

    __tablename__ = "frame_sets"

    sequence_id: Mapped[str] = mapped_column(
        ForeignKey("sequences.id", ondelete="CASCADE"), primary_key=True
    )
    frame: Mapped[int] = mapped_column("frame_index", Integer, primary_key=True)
    missing: Mapped[list[str]] = mapped_column(JSON, default=list)
    """Camera ids that did not deliver."""
    flags: Mapped[list[str]] = mapped_column(JSON, default=list)
    """Human-readable synchronisation problems."""


class FrameErrorRow(Base):
    __tablename__ = "frame_errors"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    sequence_id: Mapped[str] = mapped_column(
        ForeignKey("sequences.id", ondelete="CASCADE"), index=True
    )
    frame: Mapped[int] = mapped_column("frame_index", Integer)
    stage: Mapped[str] = mapped_column(String(32))
    message: Mapped[str] = mapped_column(Text)

    sequence: Mapped[SequenceRow] = relationship(back_populates="frame_errors")
