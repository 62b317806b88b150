"""Where a sequence's files live under the data directory, and atomic writes.

Layout::

    <data_dir>/stc.sqlite3
    <data_dir>/tmp/                       uploads and imports being checked
    <data_dir>/sequences/<id>/capture/    the recorded capture directory (drivers.recording)
    <data_dir>/sequences/<id>/meshes/     an imported mesh sequence, <frame:06d>.ply
    <data_dir>/sequences/<id>/reconstruction/   per-frame meshes written by processing
    <data_dir>/sequences/<id>/skeleton/<stage>.json

Every path is built from a validated sequence id, so no request can name a file outside
the data directory.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from pathlib import Path

from drivers.recording import CaptureLayout

SEQUENCE_ID_PATTERN = re.compile(r"^[0-9]{8}T[0-9]{6}-[0-9a-f]{6}$")
CAMERA_ID_PATTERN = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


class InvalidIdentifierError(ValueError):
    """A sequence or camera id that is not of the allowed form."""


class SequenceFiles:
    """Paths of the sequences' files under ``data_dir``."""

    def __init__(self, data_dir: Path) -> None:
        self.data_dir = Path(data_dir).resolve()
        self.sequences_root = self.data_dir / "sequences"
        self.tmp_root = self.data_dir / "tmp"
        self.sequences_root.mkdir(parents=True, exist_ok=True)
        self.tmp_root.mkdir(parents=True, exist_ok=True)

    def sequence_dir(self, sequence_id: str) -> Path:
        if not SEQUENCE_ID_PATTERN.match(sequence_id):
            raise InvalidIdentifierError(f"{sequence_id!r} is not a sequence id")
        return self.sequences_root / sequence_id

    def capture_dir(self, sequence_id: str) -> Path:
        return self.sequence_dir(sequence_id) / "capture"

    def mesh_dir(self, sequence_id: str) -> Path:
        return self.sequence_dir(sequence_id) / "meshes"

    def reconstruction_dir(self, sequence_id: str) -> Path:
        return self.sequence_dir(sequence_id) / "reconstruction"

    def skeleton_path(self, sequence_id: str, stage: str) -> Path:
        if not re.fullmatch(r"[a-z]{1,16}", stage):
            raise InvalidIdentifierError(f"{stage!r} is not a skeleton stage")
        return self.sequence_dir(sequence_id) / "skeleton" / f"{stage}.json"

    def frame_image(self, sequence_id: str, frame_index: int, camera_id: str) -> Path | None:
        """The stored image of one camera in one frame set, or None."""
        if not CAMERA_ID_PATTERN.match(camera_id):
            raise InvalidIdentifierError(f"{camera_id!r} is not a camera id")
        if frame_index < 0:
            return None
        return CaptureLayout(self.capture_dir(sequence_id)).image_path(frame_index, camera_id)

    def frame_mesh(self, sequence_id: str, frame_index: int) -> Path | None:
        """The mesh of one frame: the reconstruction if processed, else an imported one."""
        if frame_index < 0:
            return None
        name = f"{frame_index:06d}.ply"
        for folder in (self.reconstruction_dir(sequence_id), self.mesh_dir(sequence_id)):
            if (folder / name).is_file():
                return folder / name
        return None

    def new_tmp_dir(self, prefix: str) -> Path:
        return Path(tempfile.mkdtemp(prefix=prefix, dir=self.tmp_root))

    def remove_sequence(self, sequence_id: str) -> None:
        folder = self.sequence_dir(sequence_id)
        if folder.exists():
            # Rename first so a crash halfway leaves no half-deleted sequence folder.
            doomed = self.new_tmp_dir(f"deleted-{sequence_id}-")
            os.replace(folder, doomed / "sequence")
            shutil.rmtree(doomed, ignore_errors=True)

    def clear_tmp(self) -> None:
        """Remove leftovers of uploads a previous run did not finish."""
        for entry in self.tmp_root.iterdir():
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry, ignore_errors=True)
            else:
                entry.unlink(missing_ok=True)
