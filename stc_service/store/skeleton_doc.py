"""The skeleton JSON document (DESIGN.md "Skeleton JSON"): typed model and CSV rendering."""

from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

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

    @model_validator(mode="after")
    def _finite(self) -> SkeletonFrame:
        if len(self.confidence) != N_JOINTS:
            raise ValueError(f"confidence must have {N_JOINTS} entries")
        for point in self.joints:
            if point is not None and not all(math.isfinite(c) for c in point):
                raise ValueError(f"frame {self.index}: joint coordinates must be finite")
        return self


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

    @model_validator(mode="after")
    def _joint_table(self) -> SkeletonDocument:
        if tuple(self.joint_names) != JOINT_NAMES or self.parents != PARENTS.tolist():
            raise ValueError("joint_names and parents must be the standard 20-joint table")
        return self
