"""The store: sequence metadata in SQLAlchemy (SQLite by default) and files on disk."""

from stc_service.fileio import atomic_write_bytes, atomic_write_text
from stc_service.skeleton.document import (
    SkeletonDocument,
    SkeletonFrame,
)
from stc_service.store.files import SequenceFiles
from stc_service.store.models import SequenceKind, SequenceStatus
from stc_service.store.repository import (
    FrameError,
    RecoveryReport,
    SequenceNotFoundError,
    SequenceRecord,
    SequenceStore,
    StoredFrameSet,
    StoreError,
)

__all__ = [
    "FrameError",
    "RecoveryReport",
    "SequenceFiles",
    "SequenceKind",
    "SequenceNotFoundError",
    "SequenceRecord",
    "SequenceStatus",
    "SequenceStore",
    "SkeletonDocument",
    "SkeletonFrame",
    "StoreError",
    "StoredFrameSet",
    "atomic_write_bytes",
    "atomic_write_text",
]
