"""The skeleton JSON document: the one schema of a skeleton file, upload and API response.

``SkeletonSequence`` (the array form, ``skeleton.sequence``) is read from it
(:meth:`SkeletonSequence.from_dict` validates through :class:`SkeletonDocument`) and
written in it (:meth:`SkeletonSequence.to_dict`); ``problems`` lists the frames that were
flagged or rejected, on every path (CLI files, the API, exports).
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from stc_service.skeleton.joints import JOINT_NAMES, N_JOINTS, PARENTS

SkeletonStage = Literal["initial", "aligned", "final", "truth"]
SKELETON_STAGES: tuple[str, ...] = ("initial", "aligned", "final", "truth")

Point3 = tuple[float, float, float]


class SkeletonFrame(BaseModel):
    model_config = ConfigDict(extra="forbid")

    index: int = Field(ge=0)
    t: float = Field(ge=0)
    joints: list[Point3 | None] = Field(min_length=N_JOINTS, max_length=N_JOINTS)
    """(20,) world metres per joint; null where the joint was not found."""
    confidence: list[float] = Field(default_factory=lambda: [1.0] * N_JOINTS)
    filled: list[str] | None = Field(default=None, max_length=N_JOINTS)
    """Names of the joints an export's gap policy filled in this frame (optional key)."""

    @model_validator(mode="after")
    def _finite(self) -> SkeletonFrame:
        if len(self.confidence) != N_JOINTS:
            raise ValueError(f"confidence must have {N_JOINTS} entries")
        for point in self.joints:
            if point is not None and not all(math.isfinite(c) for c in point):
                raise ValueError(f"frame {self.index}: joint coordinates must be finite")
        return self


class SkeletonProblem(BaseModel):
    """A frame that was flagged or rejected, and why."""

    model_config = ConfigDict(extra="forbid")

    index: int
    reason: str


class SkeletonDocument(BaseModel):
    """A 20-joint skeleton per frame, in world metres, +z up."""

    model_config = ConfigDict(extra="ignore")

    joint_names: list[str] = Field(default_factory=lambda: list(JOINT_NAMES))
    parents: list[int] = Field(default_factory=lambda: PARENTS.tolist())
    fps: float = Field(gt=0)
    units: Literal["m"] = "m"
    up: Literal["+z"] = "+z"
    stage: SkeletonStage
    frames: list[SkeletonFrame]
    problems: list[SkeletonProblem] = Field(default_factory=list)

    @field_validator("joint_names")
    @classmethod
    def _standard_names(cls, names: list[str]) -> list[str]:
        if tuple(names) != JOINT_NAMES:
            raise ValueError("joint_names must be the 20 standard joints in Kinect v1 order")
        return names

    @field_validator("parents")
    @classmethod
    def _standard_parents(cls, parents: list[int]) -> list[int]:
        if parents != PARENTS.tolist():
            raise ValueError("parents must be the standard 20-joint table")
        return parents
