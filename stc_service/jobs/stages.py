"""The calls into the reconstruction and skeleton packages, one small function per stage.

The tasks go through these so that each stage's inputs, outputs and errors are in one place.
A stage whose module is not installed raises :class:`StageUnavailableError` (recorded as the
frame's failure, like any other).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType

import numpy as np

from stc_service.skeleton.align import AlignParams, align_left_right
from stc_service.skeleton.initial import FrameSkeleton, InitialParams, initial_skeleton
from stc_service.skeleton.temporal import AdjustParams, adjust_sequence

DEFAULT_FACING = (0.0, 1.0, 0.0)
"""The simulated actor's start orientation (+y), used when nothing else says."""


class StageUnavailableError(RuntimeError):
    """A pipeline stage whose implementation is missing from this installation."""


def _module(name: str) -> ModuleType:
    try:
        return importlib.import_module(name)
    except ModuleNotFoundError as exc:
        raise StageUnavailableError(
            f"{name} is not available ({exc}); install the complete stc-capture package"
        ) from None


def describe_failure(exc: BaseException) -> str:
    """One line saying why a stage failed: the typed reason where the error carries one."""
    reason = getattr(exc, "reason", None)
    detail = getattr(exc, "detail", None)
    if reason is not None and detail:
        return f"{getattr(reason, 'value', reason)}: {detail}"
    if isinstance(exc, StageUnavailableError):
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
class FrameInput:
    """What reconstruction needs of one frame (built by ``capture_io``) plus the facing.

    data : capture_io's frame object, passed to ``reconstruct_frame`` as is
    facing : (3,) float, the actor's expected forward direction in world coordinates
    """

    data: object
    facing: np.ndarray


@dataclass(frozen=True)
class ReconstructedMesh:
    """vertices : (V, 3) float world metres; faces : (F, 3) int; timings : s by sub-stage."""

    vertices: np.ndarray
    faces: np.ndarray
    timings: dict[str, float] = field(default_factory=dict)


def read_frame(capture_dir: Path, index: int) -> FrameInput:
    """Frame ``index`` of a recorded capture directory, through ``capture_io``."""
    capture_io = _module("stc_service.jobs.capture_io")
    data = capture_io.read_frame_set(Path(capture_dir), index)
    facing = np.asarray(getattr(data, "facing", DEFAULT_FACING), dtype=np.float64)
    return FrameInput(data=data, facing=facing)


def reconstruct(frame: FrameInput, params: object | None) -> ReconstructedMesh:
    """A frame set -> the body mesh in world metres (raises ``ReconstructionError``)."""
    pipeline = _module("stc_service.reconstruction.pipeline")
    result = pipeline.reconstruct_frame(frame.data, params)
    timings = {str(k): float(v) for k, v in dict(getattr(result, "timings", {}) or {}).items()}
    return ReconstructedMesh(
        vertices=np.asarray(result.vertices, dtype=np.float64),
        faces=np.asarray(result.faces, dtype=np.int64),
        timings=timings,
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
