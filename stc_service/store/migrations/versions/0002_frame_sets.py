"""Frame sets with a problem get a row each (``frame_sets``) instead of two JSON columns on
the sequence that every recorded set rewrote whole: a long take made recording a set, and
reading the sequence, cost more with every set. The sequence keeps two counters.

Revision ID: 0002_frame_sets
Revises: 0001_baseline
"""

from __future__ import annotations

import json
from typing import Any

import sqlalchemy as sa
from alembic import op

revision = "0002_frame_sets"
down_revision = "0001_baseline"
branch_labels = None
depends_on = None


def _by_frame(value: Any) -> dict[int, list[str]]:
    if isinstance(value, str):
        value = json.loads(value or "{}")
    return {int(k): list(v) for k, v in (value or {}).items() if v}


def upgrade() -> None:
    frame_sets = op.create_table(
        "frame_sets",
        sa.Column(
            "sequence_id",
            sa.String(40),
            sa.ForeignKey("sequences.id", ondelete="CASCADE"),
            primary_key=True,
        ),
        sa.Column("frame_index", sa.Integer(), primary_key=True),
        sa.Column("missing", sa.JSON(), nullable=False),
        sa.Column("flags", sa.JSON(), nullable=False),
    )
    connection = op.get_bind()
    rows = connection.execute(sa.text("SELECT id, missing_views, sync_flags FROM sequences"))
    counters: dict[str, tuple[int, int]] = {}
    copied: list[dict[str, Any]] = []
    for sequence_id, missing_views, sync_flags in rows.all():
        missing, flags = _by_frame(missing_views), _by_frame(sync_flags)
        counters[sequence_id] = (len(missing), len(flags))
        copied += [
            {
                "sequence_id": sequence_id,
                "frame_index": frame,
                "missing": missing.get(frame, []),
                "flags": flags.get(frame, []),
            }
            for frame in sorted(missing.keys() | flags.keys())
        ]
    if copied:
        op.bulk_insert(frame_sets, copied)
    # plain ALTER TABLE (SQLite >= 3.35 drops columns itself): a batch migration would copy
    # and drop the table, and with foreign keys on, the drop deletes the child rows
    op.add_column(
        "sequences",
        sa.Column("frames_missing_views", sa.Integer(), nullable=False, server_default="0"),
    )
    op.add_column(
        "sequences", sa.Column("frames_flagged", sa.Integer(), nullable=False, server_default="0")
    )
    op.drop_column("sequences", "missing_views")
    op.drop_column("sequences", "sync_flags")
    for sequence_id, (n_missing, n_flagged) in counters.items():
        connection.execute(
            sa.text(
                "UPDATE sequences SET frames_missing_views = :m, frames_flagged = :f WHERE id = :id"
            ),
            {"m": n_missing, "f": n_flagged, "id": sequence_id},
        )


def downgrade() -> None:
    connection = op.get_bind()
    problems: dict[str, tuple[dict[str, list[str]], dict[str, list[str]]]] = {}
    rows = connection.execute(
        sa.text("SELECT sequence_id, frame_index, missing, flags FROM frame_sets")
    )
    for sequence_id, frame, missing, flags in rows.all():
        by_missing, by_flags = problems.setdefault(sequence_id, ({}, {}))
        missing, flags = json.loads(missing), json.loads(flags)
        if missing:
            by_missing[str(frame)] = missing
        if flags:
            by_flags[str(frame)] = flags
    for name in ("missing_views", "sync_flags"):
        op.add_column("sequences", sa.Column(name, sa.JSON(), nullable=False, server_default="{}"))
    op.drop_column("sequences", "frames_missing_views")
    op.drop_column("sequences", "frames_flagged")
    for sequence_id, (by_missing, by_flags) in problems.items():
        connection.execute(
            sa.text("UPDATE sequences SET missing_views = :m, sync_flags = :f WHERE id = :id"),
            {"m": json.dumps(by_missing), "f": json.dumps(by_flags), "id": sequence_id},
        )
    op.drop_table("frame_sets")
