"""A skeleton sequence and its skeleton-JSON form (DESIGN.md, "Skeleton JSON")."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from stc_service.skeleton.joints import JOINT_NAMES, N_JOINTS, PARENTS

STAGES = ("truth", "initial", "aligned", "final")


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
        if not isinstance(doc, dict):
            raise SkeletonFormatError("a skeleton JSON document is an object")
        try:
            names = tuple(doc["joint_names"])
            if names != JOINT_NAMES:
                raise SkeletonFormatError(
                    "joint_names must be the 20 standard joints in Kinect v1 order"
                )
            if doc.get("units", "m") != "m":
                raise SkeletonFormatError("units must be 'm'")
            frames = doc["frames"]
            T = len(frames)
            joints = np.full((T, N_JOINTS, 3), np.nan)
            confidence = np.zeros((T, N_JOINTS))
            indices = np.zeros(T, dtype=np.int64)
            for i, frame in enumerate(frames):
                indices[i] = int(frame["index"])
                pts = frame["joints"]
                if len(pts) != N_JOINTS:
                    raise SkeletonFormatError(f"frame {i}: expected 20 joints, got {len(pts)}")
                for j, p in enumerate(pts):
                    if p is not None:
                        if len(p) != 3 or not all(math.isfinite(float(v)) for v in p):
                            raise SkeletonFormatError(f"frame {i} joint {j}: not a finite 3-vector")
                        joints[i, j] = p
                conf = frame.get("confidence")
                confidence[i] = conf if conf is not None else np.isfinite(joints[i, :, 0])
            problems = tuple((int(p["index"]), str(p["reason"])) for p in doc.get("problems", []))
            return cls(joints, confidence, float(doc["fps"]), str(doc["stage"]), indices, problems)
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, SkeletonFormatError):
                raise
            raise SkeletonFormatError(f"not a skeleton JSON document: {exc}") from None
