"""Baseline: the tables of the release before migrations (sequences, frame_errors).

A database that release made has these tables and no ``alembic_version``; the store stamps
it with this revision instead of running it (``database.migrate``).

Revision ID: 0001_baseline
Revises:
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0001_baseline"
down_revision = None
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "sequences",
        sa.Column("id", sa.String(40), primary_key=True),
        sa.Column("kind", sa.String(24), nullable=False),
        sa.Column("status", sa.String(16), nullable=False),
        sa.Column("action", sa.String(64), nullable=False),
        sa.Column("notes", sa.Text(), nullable=False),
        sa.Column("fps", sa.Float(), nullable=False),
        sa.Column("n_frames_planned", sa.Integer(), nullable=False),
        sa.Column("n_frames_captured", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("message", sa.Text(), nullable=False),
        sa.Column("progress", sa.JSON(), nullable=False),
        sa.Column("timings", sa.JSON(), nullable=False),
        sa.Column("missing_views", sa.JSON(), nullable=False),
        sa.Column("sync_flags", sa.JSON(), nullable=False),
        sa.Column("skeleton_stages", sa.JSON(), nullable=False),
        sa.Column("process_attempts", sa.Integer(), nullable=False),
    )
    op.create_index("ix_sequences_status", "sequences", ["status"])
    op.create_index("ix_sequences_created_at", "sequences", ["created_at"])
    op.create_table(
        "frame_errors",
        sa.Column("id", sa.Integer(), primary_key=True, autoincrement=True),
        sa.Column(
            "sequence_id",
            sa.String(40),
            sa.ForeignKey("sequences.id", ondelete="CASCADE"),
            nullable=False,
        ),
        sa.Column("frame_index", sa.Integer(), nullable=False),
        sa.Column("stage", sa.String(32), nullable=False),
        sa.Column("message", sa.Text(), nullable=False),
    )
    op.create_index("ix_frame_errors_sequence_id", "frame_errors", ["sequence_id"])


def downgrade() -> None:
    op.drop_table("frame_errors")
    op.drop_table("sequences")
