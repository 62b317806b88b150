"""The on-disk results of a job, written atomically so a restart loses nothing.

::

    <out_dir>/<mesh_folder>/<frame:06d>.ply     per-frame mesh, world metres
    <out_dir>/frames/<frame:06d>.json           per-frame outcome (FrameOutcome.to_dict)
    <out_dir>/skeleton_initial.json             skeleton JSON (``skeleton.document``), one per stage
    <out_dir>/skeleton_aligned.json
    <out_dir>/skeleton_final.json

Every name is fixed by the frame index or the stage, so writing a result twice replaces it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from stc_service.export.ply import VISUAL_HULL_COMMENT, write_ply
from stc_service.export.provenance import Provenance
from stc_service.export.skeleton_json import write_skeleton
from stc_service.fileio import atomic_write_json
from stc_service.jobs.outcome import FrameOutcome, OutcomeFormatError
from stc_service.skeleton.sequence import SkeletonSequence


class JobOutputs:
    """Paths and writers of one job's results under ``root``."""

    def __init__(self, root: Path, mesh_folder: str = "meshes") -> None:
        self.root = Path(root).resolve()
        self.mesh_dir = (self.root / mesh_folder).resolve()
        self.frames_dir = self.root / "frames"

    def mesh_path(self, index: int) -> Path:
        return self.mesh_dir / f"{index:06d}.ply"

    def outcome_path(self, index: int) -> Path:
        return self.frames_dir / f"{index:06d}.json"

    def skeleton_path(self, stage: str) -> Path:
        return self.root / f"skeleton_{stage}.json"

    def write_mesh(self, index: int, vertices: np.ndarray, faces: np.ndarray) -> Path:
        """vertices : (V, 3) float world metres, faces : (F, 3) int -> the frame's PLY
        (marked as a visual hull: ``VISUAL_HULL_COMMENT``)."""
        path = self.mesh_path(index)
        write_ply(path, vertices, faces, VISUAL_HULL_COMMENT)
        return path

    def write_outcome(self, outcome: FrameOutcome) -> Path:
        path = self.outcome_path(outcome.index)
        atomic_write_json(path, outcome.to_dict())
        return path

    def read_outcome(self, index: int) -> FrameOutcome | None:
        """The stored outcome of a frame, or None when there is none (or it is unreadable)."""
        path = self.outcome_path(index)
        try:
            return FrameOutcome.from_dict(json.loads(path.read_text(encoding="utf-8")))
        except (OSError, json.JSONDecodeError, OutcomeFormatError):
            return None

    def stored_indices(self) -> list[int]:
        """Frame indices that have an outcome file, sorted."""
        if not self.frames_dir.is_dir():
            return []
        return sorted(int(p.stem) for p in self.frames_dir.glob("[0-9]*.json") if p.stem.isdigit())

    def write_sequences(
        self, sequences: dict[str, SkeletonSequence], provenance: Provenance | None = None
    ) -> dict[str, Path]:
        """Write one skeleton JSON per stage, each with the take's provenance (sequence id,
        calibration identity; ``export/provenance.py``); returns stage -> path."""
        paths = {}
        for stage, sequence in sequences.items():
            paths[stage] = self.skeleton_path(stage)
            write_skeleton(paths[stage], sequence, provenance)
        return paths

    def remove_stale_temporaries(self) -> int:
        """Delete half-written temporaries a killed worker left (``.<name>.*.tmp``)."""
        removed = 0
        for folder in {self.mesh_dir, self.frames_dir, self.root}:
            if folder.is_dir():
                for leftover in folder.glob(".*.tmp"):
                    leftover.unlink(missing_ok=True)
                    removed += 1
        return removed
