"""The store's tables as the release before migrations defined them (a frozen copy of
``stc_service/store/models.py`` at that release, no ORM relationships): tests build a
database the way that release did, with ``create_all`` from these."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import JSON, DateTime, Float, ForeignKey, Integer, String, Text
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column


class PreviousBase(DeclarativeBase):
    pass


class PreviousSequenceRow(PreviousBase):
    __tablename__ = "sequences"

    id: Mapped[str] = mapped_column(String(40), primary_key=True)
    kind: Mapped[str] = mapped_column(String(24))
    status: Mapped[str] = mapped_column(String(16), index=True)
    action: Mapped[str] = mapped_column(String(64), default="")
    notes: Mapped[str] = mapped_column(Text, default="")
    fps: Mapped[float] = mapped_column(Float)
    n_frames_planned: Mapped[int] = mapped_column(Integer, default=0)
    n_frames_captured: Mapped[int] = mapped_column(Integer, default=0)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), index=True)
    updated_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    message: Mapped[str] = mapped_column(Text, default="")
    progress: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    timings: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    missing_views: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    sync_flags: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    skeleton_stages: Mapped[list[str]] = mapped_column(JSON, default=list)
    process_attempts: Mapped[int] = mapped_column(Integer, default=0)


class PreviousFrameErrorRow(PreviousBase):
    __tablename__ = "frame_errors"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    sequence_id: Mapped[str] = mapped_column(
        ForeignKey("sequences.id", ondelete="CASCADE"), index=True
    )
    frame_index: Mapped[int] = mapped_column(Integer)
    stage: Mapped[str] = mapped_column(String(32))
    message: Mapped[str] = mapped_column(Text)
