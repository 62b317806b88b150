"""The calls into the reconstruction and skeleton packages, one small function per stage.

The tasks go through these so that each stage's inputs, outputs and errors are in one place.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Literal

import numpy as np

from drivers.recording import CaptureFormatError, CaptureLayout
from stc_service.jobs.capture_io import Capture, CaptureFrame, reconstruct_frame_set
from stc_service.jobs.errors import JobInputError
from stc_service.reconstruction.pipeline import FrameStats, ReconstructionParams
from stc_service.skeleton.align import AlignParams, align_left_right
from stc_service.skeleton.initial import FrameSkeleton, InitialParams, initial_skeleton
from stc_service.skeleton.temporal import AdjustParams, adjust_sequence

DEFAULT_FACING = (0.0, 1.0, 0.0)
"""The simulated actor's start orientation (+y), used when nothing else says."""


def describe_failure(exc: BaseException) -> str:
    """One line saying why a stage failed: the typed reason where the error carries one."""
    reason = getattr(exc, "reason", None)
    detail = getattr(exc, "detail", None)
    if reason is not None and detail:
        return f"{getattr(reason, 'value', reason)}: {detail}"
    if isinstance(exc, JobInputError | CaptureFormatError):  # names the file and the fix
        return str(exc)
    return f"{type(exc).__name__}: {exc}"


def preload() -> list[str]:
    """Import the heavy modules of every stage now (on a worker: before its first frame);
    returns the ones that are missing."""
    missing = []
    for name in (
        "open3d",
        "cv2",
        "stc_service.jobs.capture_io",
        "stc_service.reconstruction.pipeline",
        "stc_service.jobs.tasks",
    ):
        try:
            importlib.import_module(name)
        except ImportError:
            missing.append(name)
    return missing


@dataclass(frozen=True)
class ReconstructedMesh:
    """vertices : (V, 3) float world metres; faces : (F, 3) int; timings : s by sub-stage;
    problems : what the reconstruction noted about the views (missing, dropped, cut off)."""

    vertices: np.ndarray
    faces: np.ndarray
    timings: dict[str, float] = field(default_factory=dict)
    problems: tuple[str, ...] = ()


@lru_cache(maxsize=2)
def _open_capture(capture_dir: str, rig_mtime_ns: int, finished: bool) -> Capture:
    # one per worker process and take: clean plates are read once; a frame set that lands
    # while the take records is looked up in the index afresh (Capture.recorded_missing)
    return Capture(Path(capture_dir))


def _mtime_ns(path: Path) -> int:
    try:
        return path.stat().st_mtime_ns
    except OSError:
        return -1


def read_frame(
    capture_dir: Path, index: int, on_unreadable: Literal["fail", "skip"] = "skip"
) -> CaptureFrame:
    """Frame ``index`` of a recorded capture directory (raises ``ReconstructionError`` for
    an empty frame set, ``CaptureFormatError`` for a bad directory). An image file that
    cannot be decoded is left out like a missing view and recorded (``unreadable``), or
    fails the frame with ``on_unreadable="fail"`` (strict)."""
    root = Path(capture_dir).resolve()
    layout = CaptureLayout(root)
    capture = _open_capture(str(root), _mtime_ns(layout.rig_path), layout.summary_path.is_file())
    return capture.frame(index, on_unreadable)


def _view_problems(stats: FrameStats) -> tuple[str, ...]:
    problems = []
    if stats.views_missing:
        problems.append("views missing: " + ", ".join(stats.views_missing))
    problems += [f"view {cam} dropped: {why}" for cam, why in stats.views_dropped.items()]
    if stats.views_touching_border:
        problems.append(
            "silhouette touches the image border in: " + ", ".join(stats.views_touching_border)
        )
    if not stats.watertight:
        problems.append("mesh is not watertight")
    return tuple(problems)


def reconstruct(frame: CaptureFrame, params: ReconstructionParams | None) -> ReconstructedMesh:
    """A frame set -> the body mesh in world metres (raises ``ReconstructionError``)."""
    mesh = reconstruct_frame_set(frame, params)
    unreadable = tuple(f"view {cam} dropped: {why}" for cam, why in frame.unreadable.items())
    return ReconstructedMesh(
        vertices=np.asarray(mesh.vertices, dtype=np.float64),
        faces=np.asarray(mesh.faces, dtype=np.int64),
        timings={str(k): float(v) for k, v in mesh.timings.items() if k != "total"},
        problems=unreadable + _view_problems(mesh.stats),
    )


def extract_skeleton(
    vertices: np.ndarray, faces: np.ndarray, facing: np.ndarray, params: InitialParams | None
) -> FrameSkeleton:
    """The initial 20-joint skeleton of one mesh (raises ``MeshRejected``)."""
    return initial_skeleton(vertices, faces, params, facing=facing)


def align(
    joints: np.ndarray, confidence: np.ndarray, params: AlignParams
) -> tuple[np.ndarray, np.ndarray]:
    """joints : (T, 20, 3), confidence : (T, 20) -> left/right-consistent (joints, confidence)."""
    result = align_left_right(joints, confidence, params)
    return result.joints, result.confidence


def adjust(
    joints: np.ndarray, confidence: np.ndarray, params: AdjustParams | None
) -> tuple[np.ndarray, np.ndarray]:
    """The temporal adjustment: aligned (T, 20, 3) -> final (T, 20, 3) without NaN, and the
    final confidence (T, 20): the data weight each joint kept (0 where it was filled)."""
    result = adjust_sequence(joints, confidence, params)
    return np.asarray(result.joints), np.clip(np.asarray(result.weights, dtype=float), 0.0, 1.0)
