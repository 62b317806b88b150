"""The sequence store: metadata rows in the database, files under the data directory.

All methods are thread-safe (one short session per call) and return plain frozen
records, never live ORM objects, so callers on any thread can use the results.
"""

from __future__ import annotations

import contextlib
import secrets
import shutil
import threading
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, fields
from datetime import datetime, timezone
from pathlib import Path

from sqlalchemy import Engine, func, select
from sqlalchemy.orm import Session, sessionmaker

from drivers.recording import CaptureFormatError, CaptureLayout, complete_frames, read_index
from stc_service.export.provenance import capture_provenance
from stc_service.export.skeleton_json import write_skeleton
from stc_service.fileio import atomic_write_json
from stc_service.skeleton.document import SkeletonDocument
from stc_service.skeleton.sequence import SkeletonSequence
from stc_service.store.database import make_engine, make_session_factory
from stc_service.store.files import SEQUENCE_ID_PATTERN, SequenceFiles
from stc_service.store.models import (
    FrameErrorRow,
    FrameSetRow,
    SequenceKind,
    SequenceRow,
    SequenceStatus,
)
from stc_service.store.redact import PathRedactor


class StoreError(Exception):
    """Base of the store's errors."""


class SequenceNotFoundError(StoreError, LookupError):
    def __init__(self, sequence_id: str) -> None:
        super().__init__(f"no sequence {sequence_id!r}; list them with GET /sequences")
        self.sequence_id = sequence_id


@dataclass(frozen=True)
class FrameError:
    frame: int
    stage: str
    message: str


LISTED_FRAME_SETS = 100
"""How many frame sets with missing views, and with sync flags, a sequence's record lists;
the rest are counted, and paged with :meth:`SequenceStore.problem_frame_sets`."""


@dataclass(frozen=True)
class SequenceRecord:
    """A snapshot of one sequence's metadata.

    missing_views : frame index -> camera ids that did not deliver, for the first
        ``LISTED_FRAME_SETS`` such frame sets (``frames_missing_views`` counts them all)
    sync_flags : frame index -> synchronisation problems, likewise (``frames_flagged``)
    frame_errors : the processing errors; ``list`` leaves the three of them empty
    """

    id: str
    kind: SequenceKind
    status: SequenceStatus
    action: str
    notes: str
    fps: float
    frames_planned: int
    frames_captured: int
    created_at: datetime
    updated_at: datetime
    message: str
    progress: dict[str, dict[str, int]]
    timings: dict[str, float]
    frames_missing_views: int
    frames_flagged: int
    skeleton_stages: tuple[str, ...]
    process_attempts: int
    missing_views: dict[int, list[str]] = field(default_factory=dict)
    sync_flags: dict[int, list[str]] = field(default_factory=dict)
    frame_errors: tuple[FrameError, ...] = ()


@dataclass(frozen=True)
class ProblemFrameSet:
    """A recorded frame set with missing views or sync flags."""

    frame: int
    missing: list[str]
    flags: list[str]


@dataclass(frozen=True)
class StoredFrameSet:
    """A frame set on disk, as the store records it: its missing views and sync flags."""

    index: int
    missing: Iterable[str] = ()
    flags: Iterable[str] = ()


@dataclass(frozen=True)
class RecoveryReport:
    """What start-up recovery did."""

    interrupted: tuple[str, ...]
    """Sequences that were capturing when the service died (now ``interrupted``)."""
    to_process: tuple[str, ...]
    """Sequences whose processing had not finished and must be queued again."""


def _utc(value: datetime) -> datetime:
    return value if value.tzinfo else value.replace(tzinfo=timezone.utc)


def _now() -> datetime:
    return datetime.now(timezone.utc)


def new_sequence_id(now: datetime | None = None) -> str:
    """Time-sortable id, e.g. ``20260101T120000-a1b2c3``."""
    stamp = (now or _now()).strftime("%Y%m%dT%H%M%S")
    return f"{stamp}-{secrets.token_hex(3)}"


_PER_FRAME = ("missing_views", "sync_flags", "frame_errors")
"""The record's fields from the per-frame tables, not the sequence's row."""


def _record(row: SequenceRow, **details: object) -> SequenceRecord:
    """The record of ``row`` (their fields have the same names), with ``details``: the
    per-frame fields that come from other tables."""
    values = {
        f.name: getattr(row, f.name) for f in fields(SequenceRecord) if f.name not in _PER_FRAME
    }
    values.update(
        kind=SequenceKind(row.kind),
        status=SequenceStatus(row.status),
        created_at=_utc(row.created_at),
        updated_at=_utc(row.updated_at),
        progress={k: dict(v) for k, v in (row.progress or {}).items()},
        timings=dict(row.timings or {}),
        skeleton_stages=tuple(row.skeleton_stages or ()),
    )
    return SequenceRecord(**values, **details)  # type: ignore[arg-type]


class SequenceStore:
    """Sequences: create, update from capture and processing, list, delete, recover."""

    def __init__(self, engine: Engine, files: SequenceFiles) -> None:
        self.engine = engine
        self.files = files
        self.redact = PathRedactor(files.data_dir)
        self._sessions: sessionmaker[Session] = make_session_factory(engine)
        # Updates read, merge and write JSON columns; one writer at a time keeps concurrent
        # updates from the capture thread, workers and requests from losing each other.
        self._write_lock = threading.RLock()

    @classmethod
    def open(cls, database_url: str, data_dir: Path) -> SequenceStore:
        files = SequenceFiles(data_dir)  # creates the data directory the SQLite file lives in
        return cls(make_engine(database_url), files)

    def close(self) -> None:
        self.engine.dispose()

    # --- helpers -------------------------------------------------------------------
    @contextmanager
    def _writing(self) -> Iterator[Session]:
        with self._write_lock, self._sessions.begin() as session:
            yield session

    @staticmethod
    def _delete_frame_rows(session: Session, sequence_id: str) -> None:
        for table in (FrameErrorRow, FrameSetRow):
            session.query(table).filter(table.sequence_id == sequence_id).delete()

    def _load(self, session: Session, sequence_id: str) -> SequenceRow:
        row = (
            session.get(SequenceRow, sequence_id)
            if SEQUENCE_ID_PATTERN.match(sequence_id)
            else None
        )
        if row is None:
            raise SequenceNotFoundError(sequence_id)
        return row

    # --- create and read -----------------------------------------------------------
    def create(
        self,
        *,
        kind: SequenceKind,
        status: SequenceStatus,
        fps: float,
        frames_planned: int = 0,
        action: str = "",
        notes: str = "",
    ) -> SequenceRecord:
        now = _now()
        row = SequenceRow(
            id=new_sequence_id(now),
            kind=kind.value,
            status=status.value,
            action=action,
            notes=notes,
            fps=fps,
            frames_planned=frames_planned,
            frames_captured=0,
            created_at=now,
            updated_at=now,
            message="",
            progress={},
            timings={},
            frames_missing_views=0,
            frames_flagged=0,
            skeleton_stages=[],
            process_attempts=0,
        )
        # the folder first: a sequence whose folder cannot be made leaves no row behind
        folder = self.files.sequence_dir(row.id)
        folder.mkdir(parents=True, exist_ok=True)
        try:
            with self._writing() as session:
                session.add(row)
        except BaseException:
            shutil.rmtree(folder, ignore_errors=True)
            raise
        return _record(row)

    def discard(self, sequence_id: str) -> None:
        """Remove a sequence that never got its content (a failed import): row and files."""
        self.files.remove_sequence(sequence_id)
        with self._writing() as session:
            self._delete_frame_rows(session, sequence_id)
            row = session.get(SequenceRow, sequence_id)
            if row is not None:
                session.delete(row)

    def get(self, sequence_id: str) -> SequenceRecord:
        """The sequence with its per-frame details (the first ``LISTED_FRAME_SETS``)."""
        with self._sessions() as session:
            row = self._load(session, sequence_id)
            errors = session.scalars(
                select(FrameErrorRow)
                .where(FrameErrorRow.sequence_id == sequence_id)
                .order_by(FrameErrorRow.id)
            ).all()
            listed = {
                column: {
                    r.frame: list(getattr(r, column))
                    for r in session.scalars(
                        select(FrameSetRow)
                        .where(FrameSetRow.sequence_id == sequence_id)
                        .where(func.json_array_length(getattr(FrameSetRow, column)) > 0)
                        .order_by(FrameSetRow.frame)
                        .limit(LISTED_FRAME_SETS)
                    )
                }
                for column in ("missing", "flags")
            }
            return _record(
                row,
                missing_views=listed["missing"],
                sync_flags=listed["flags"],
                frame_errors=tuple(FrameError(e.frame, e.stage, e.message) for e in errors),
            )

    def problem_frame_sets(
        self, sequence_id: str, *, offset: int = 0, limit: int = 100
    ) -> tuple[list[ProblemFrameSet], int]:
        """The recorded frame sets with missing views or sync flags, by frame index, and
        how many there are."""
        with self._sessions() as session:
            self._load(session, sequence_id)
            where = FrameSetRow.sequence_id == sequence_id
            total = session.scalar(select(func.count()).select_from(FrameSetRow).where(where))
            rows = session.scalars(
                select(FrameSetRow)
                .where(where)
                .order_by(FrameSetRow.frame)
                .offset(offset)
                .limit(limit)
            ).all()
            page = [ProblemFrameSet(r.frame, list(r.missing), list(r.flags)) for r in rows]
            return page, int(total or 0)

    def missing_cameras(self, sequence_id: str, frame_index: int) -> list[str]:
        """The cameras that did not deliver in one recorded frame set."""
        with self._sessions() as session:
            row = session.get(FrameSetRow, (sequence_id, frame_index))
            return list(row.missing) if row is not None else []

    def list(
        self, *, status: SequenceStatus | None = None, offset: int = 0, limit: int = 50
    ) -> tuple[list[SequenceRecord], int]:
        """Newest first. Deleted sequences only appear when asked for by status."""
        with self._sessions() as session:
            query = select(SequenceRow)
            count = select(func.count()).select_from(SequenceRow)
            if status is None:
                query = query.where(SequenceRow.status != SequenceStatus.DELETED.value)
                count = count.where(SequenceRow.status != SequenceStatus.DELETED.value)
            else:
                query = query.where(SequenceRow.status == status.value)
                count = count.where(SequenceRow.status == status.value)
            total = session.scalar(count) or 0
            rows = session.scalars(
                query.order_by(SequenceRow.created_at.desc(), SequenceRow.id.desc())
                .offset(offset)
                .limit(limit)
            ).all()
            return [_record(r) for r in rows], int(total)

    def counts_by_status(self) -> dict[SequenceStatus, int]:
        with self._sessions() as session:
            rows = session.execute(
                select(SequenceRow.status, func.count()).group_by(SequenceRow.status)
            ).all()
        counts = dict.fromkeys(SequenceStatus, 0)
        for status, n in rows:
            counts[SequenceStatus(status)] = int(n)
        return counts

    # --- updates -------------------------------------------------------------------
    def set_status(self, sequence_id: str, status: SequenceStatus, message: str = "") -> None:
        with self._writing() as session:
            row = self._load(session, sequence_id)
            row.status = status.value
            row.message = self.redact(message)
            if status is SequenceStatus.PROCESSING:
                row.process_attempts += 1
            row.updated_at = _now()

    def record_frame_set(
        self,
        sequence_id: str,
        frame_index: int,
        *,
        missing: Iterable[str] = (),
        flags: Iterable[str] = (),
    ) -> None:
        """One more complete frame set was written."""
        self.record_frame_sets(sequence_id, [StoredFrameSet(frame_index, missing, flags)])

    def record_frame_sets(self, sequence_id: str, frame_sets: Iterable[StoredFrameSet]) -> None:
        """More complete frame sets were written (one transaction; a set with missing views
        or sync flags adds a row, so the cost per set does not grow with the take)."""
        with self._writing() as session:
            row = self._load(session, sequence_id)
            for frame_set in frame_sets:
                row.frames_captured += 1
                missing, flags = list(frame_set.missing), list(frame_set.flags)
                if not (missing or flags):
                    continue
                row.frames_missing_views += bool(missing)
                row.frames_flagged += bool(flags)
                session.add(
                    FrameSetRow(
                        sequence_id=sequence_id, frame=frame_set.index, missing=missing, flags=flags
                    )
                )
            row.updated_at = _now()

    def set_frames_captured(self, sequence_id: str, n_frames: int) -> None:
        with self._writing() as session:
            row = self._load(session, sequence_id)
            row.frames_captured = n_frames
            row.updated_at = _now()

    def set_progress(self, sequence_id: str, stage: str, done: int, total: int) -> None:
        with self._writing() as session:
            row = self._load(session, sequence_id)
            row.progress = {**row.progress, stage: {"done": int(done), "total": int(total)}}
            row.updated_at = _now()

    def set_timing(self, sequence_id: str, stage: str, seconds: float) -> None:
        with self._writing() as session:
            row = self._load(session, sequence_id)
            row.timings = {**row.timings, stage: float(seconds)}
            row.updated_at = _now()

    def add_frame_error(self, sequence_id: str, frame_index: int, stage: str, message: str) -> None:
        with self._writing() as session:
            self._load(session, sequence_id)
            session.add(
                FrameErrorRow(
                    sequence_id=sequence_id,
                    frame=frame_index,
                    stage=stage,
                    message=self.redact(message),
                )
            )

    # --- skeletons -----------------------------------------------------------------
    def save_skeleton(
        self, sequence_id: str, skeleton: SkeletonSequence | SkeletonDocument
    ) -> Path:
        """Store one stage's skeleton JSON atomically (the one writer,
        ``export.skeleton_json.write_skeleton``, problems included) and note the stage. The
        file names the sequence and the calibration identity of its capture's rig."""
        self.get(sequence_id)
        if isinstance(skeleton, SkeletonDocument):
            skeleton = SkeletonSequence.from_document(skeleton)
        path = self.files.skeleton_path(sequence_id, skeleton.stage)
        provenance = capture_provenance(self.files.capture_dir(sequence_id), sequence_id)
        write_skeleton(path, skeleton, provenance)
        with self._writing() as session:
            row = self._load(session, sequence_id)
            if skeleton.stage not in row.skeleton_stages:
                row.skeleton_stages = [*row.skeleton_stages, skeleton.stage]
            row.updated_at = _now()
        return path

    def skeleton_file(self, sequence_id: str, stage: str) -> Path | None:
        path = self.files.skeleton_path(sequence_id, stage)
        if not path.is_file() and stage == "truth":
            # a simulated capture brings its ground truth in the capture directory
            path = self.files.capture_dir(sequence_id) / "ground_truth.json"
        return path if path.is_file() else None

    # --- delete and recovery -------------------------------------------------------
    def delete(self, sequence_id: str) -> None:
        """Remove the files and keep a ``deleted`` row (ids are never reused)."""
        self.get(sequence_id)
        self.files.remove_sequence(sequence_id)
        with self._writing() as session:
            row = self._load(session, sequence_id)
            row.status = SequenceStatus.DELETED.value
            row.skeleton_stages = []
            row.message = "deleted"
            row.frames_missing_views = row.frames_flagged = 0
            self._delete_frame_rows(session, sequence_id)
            row.updated_at = _now()

    def recover_after_restart(self) -> RecoveryReport:
        """Run once at start-up, before any capture or processing starts.

        A ``capturing`` sequence lost its capture process: it becomes ``interrupted`` with
        its frame count set to the complete frame sets on disk. ``processing`` sequences
        did not finish: they are returned to be queued again.
        """
        self.files.clear_tmp()
        interrupted: list[str] = []
        to_process: list[str] = []
        with self._writing() as session:
            rows = session.scalars(
                select(SequenceRow).where(
                    SequenceRow.status.in_(
                        [SequenceStatus.CAPTURING.value, SequenceStatus.PROCESSING.value]
                    )
                )
            ).all()
            for row in rows:
                if row.status == SequenceStatus.CAPTURING.value:
                    kept = complete_frames(self.files.capture_dir(row.id))
                    settle_capture_json(self.files.capture_dir(row.id), kept)
                    row.status = SequenceStatus.INTERRUPTED.value
                    row.frames_captured = len(kept)
                    row.message = (
                        f"the service stopped during the capture; {len(kept)} complete frame "
                        "sets were kept and can be processed"
                    )
                    row.updated_at = _now()
                    interrupted.append(row.id)
                else:
                    to_process.append(row.id)
        return RecoveryReport(tuple(interrupted), tuple(to_process))


def settle_capture_json(capture_dir: Path, kept: list[int]) -> None:
    """After a crash mid-capture, write the ``capture.json`` the recorder never wrote, so
    that it agrees with the disk: status ``interrupted``, only the complete frame sets
    ``kept`` (the index is appended just after a set is renamed into place, so it may lag
    the disk by one)."""
    try:
        index = read_index(capture_dir)
    except CaptureFormatError:
        return  # no readable index: the frame sets on disk are what counts
    if not index.recording:
        return
    on_disk = set(kept)
    frames = [f.to_json() for f in index.frames if f.index in on_disk]
    meta = {
        **index.meta,
        "status": "interrupted",
        "frame_count": len(frames),
        "stopped_at": (max(kept) + 1) if kept else 0,
        "error": "the service stopped during the capture",
        "frames": frames,
    }
    with contextlib.suppress(OSError):  # the store's row still says what happened
        atomic_write_json(CaptureLayout(capture_dir).summary_path, meta)
