"""The calls into the skeleton package, one small function per stage, and how a stage's
failure reads. (A frame's reconstruction is one call, ``reconstruct_frame``, made by the
frame task itself on the frame set ``capture_io`` read.)
"""

from __future__ import annotations

import importlib

import numpy as np

from drivers.recording import CaptureFormatError
from stc_service.jobs.errors import JobInputError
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
