"""A skeleton sequence (arrays) and its skeleton-JSON form (``skeleton.document``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from pydantic import ValidationError

from stc_service.skeleton.document import SKELETON_STAGES, SkeletonDocument
from stc_service.skeleton.joints import JOINT_NAMES, N_JOINTS, PARENTS

STAGES = SKELETON_STAGES


class SkeletonFormatError(ValueError):
    """A document that is not a valid skeleton JSON."""


@dataclass(frozen=True)
class SkeletonSequence:
    """joints : (T, 20, 3) float, world metres, NaN where a joint was not found
    confidence : (T, 20) float in [0, 1]
    frame_indices : (T,) int, the capture's frame numbers
    """

    joints: np.ndarray
    confidence: np.ndarray
    fps: float
    stage: str
    frame_indices: np.ndarray
    problems: tuple[tuple[int, str], ...] = ()
    """(frame index, reason) for frames that were flagged or rejected."""

    def __post_init__(self) -> None:
        T = self.joints.shape[0]
        if self.joints.shape != (T, N_JOINTS, 3):
            raise SkeletonFormatError(f"joints must be (T, 20, 3), got {self.joints.shape}")
        if self.confidence.shape != (T, N_JOINTS):
            raise SkeletonFormatError(f"confidence must be (T, 20), got {self.confidence.shape}")
        if self.frame_indices.shape != (T,):
            raise SkeletonFormatError("frame_indices must be (T,)")
        if self.stage not in STAGES:
            raise SkeletonFormatError(f"stage must be one of {STAGES}, got {self.stage!r}")
        if not self.fps > 0:
            raise SkeletonFormatError(f"fps must be > 0, got {self.fps}")

    @classmethod
    def from_arrays(
        cls,
        joints: np.ndarray,
        fps: float,
        stage: str,
        confidence: np.ndarray | None = None,
        frame_indices: np.ndarray | None = None,
        problems: tuple[tuple[int, str], ...] = (),
    ) -> SkeletonSequence:
        joints = np.asarray(joints, dtype=np.float64)
        T = joints.shape[0]
        if confidence is None:
            confidence = np.where(np.isfinite(joints).all(axis=2), 1.0, 0.0)
        if frame_indices is None:
            frame_indices = np.arange(T)
        return cls(
            joints,
            np.asarray(confidence, dtype=np.float64),
            float(fps),
            stage,
            np.asarray(frame_indices, dtype=np.int64),
            problems,
        )

    @property
    def n_frames(self) -> int:
        return int(self.joints.shape[0])

    def to_dict(self) -> dict[str, Any]:
        frames = []
        for i in range(self.n_frames):
            pts: list[list[float] | None] = []
            for j in range(N_JOINTS):
                p = self.joints[i, j]
                pts.append([round(float(v), 6) for v in p] if np.isfinite(p).all() else None)
            frames.append(
                {
                    "index": int(self.frame_indices[i]),
                    "t": round(float(self.frame_indices[i]) / self.fps, 6),
                    "joints": pts,
                    "confidence": [round(float(c), 4) for c in self.confidence[i]],
                }
            )
        return {
            "joint_names": list(JOINT_NAMES),
            "parents": [int(p) for p in PARENTS],
            "fps": self.fps,
            "units": "m",
            "up": "+z",
            "stage": self.stage,
            "frames": frames,
            "problems": [{"index": k, "reason": r} for k, r in self.problems],
        }

    @classmethod
    def from_dict(cls, doc: Any) -> SkeletonSequence:
        """A skeleton JSON document (validated by :class:`SkeletonDocument`) -> arrays."""
        try:
            document = SkeletonDocument.model_validate(doc)
        except ValidationError as exc:
            reasons = "; ".join(
                f"{'.'.join(str(p) for p in e['loc']) or 'document'}: {e['msg']}"
                for e in exc.errors()[:3]
            )
            raise SkeletonFormatError(f"not a skeleton JSON document: {reasons}") from None
        return cls.from_document(document)

    @classmethod
    def from_document(cls, document: SkeletonDocument) -> SkeletonSequence:
        T = len(document.frames)
        joints = np.full((T, N_JOINTS, 3), np.nan)
        confidence = np.zeros((T, N_JOINTS))
        indices = np.zeros(T, dtype=np.int64)
        for i, frame in enumerate(document.frames):
            indices[i] = frame.index
            for j, p in enumerate(frame.joints):
                if p is not None:
                    joints[i, j] = p
            given = "confidence" in frame.model_fields_set
            confidence[i] = frame.confidence if given else np.isfinite(joints[i, :, 0])
        problems = tuple((p.index, p.reason) for p in document.problems)
        return cls(joints, confidence, document.fps, document.stage, indices, problems)

    def to_document(self) -> SkeletonDocument:
        return SkeletonDocument.model_validate(self.to_dict())
