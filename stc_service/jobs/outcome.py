"""What one frame's task reports: :class:`FrameOutcome`, and its JSON form."""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from stc_service.skeleton.joints import N_JOINTS

Point = tuple[float, float, float]


class OutcomeFormatError(ValueError):
    """A frame-outcome JSON document that is not of the documented form."""


@dataclass(frozen=True)
class FrameOutcome:
    """The result of one frame's task; ``ok=False`` carries the reason instead of raising.

    index : the capture's frame number
    ok : whether the frame produced a skeleton
    stage : where it failed (``read``, ``reconstruct``, ``write_mesh``, ``skeleton``; ``lost``
        for an index the sequence never received), or ""
    error : the reason it failed, or ""
    mesh_path : the frame's mesh (PLY, world metres), or "" when none was written
    joints : 20 points (x, y, z) in world metres, None where the joint was not found;
        empty when the frame failed
    confidence : (20,) in [0, 1]; empty when the frame failed
    graph_ok : the patch graph was the expected one (else the frame is flagged)
    problems : what the skeleton extractor flagged
    timings : seconds by stage (``read``, ``reconstruct``, its sub-stages as
        ``reconstruct.<name>``, ``write_mesh``, ``skeleton``, ``total``)
    worker : the Dask worker (or ``local``) that produced it
    cpu_s : CPU seconds of the thread that ran the task, minor_faults : its minor page
        faults, by the same stages as ``timings`` (``reconstruction/usage.py``; empty in
        outcomes written before they were recorded)
    """

    index: int
    ok: bool
    stage: str = ""
    error: str = ""
    mesh_path: str = ""
    joints: tuple[Point | None, ...] = ()
    confidence: tuple[float, ...] = ()
    graph_ok: bool = False
    problems: tuple[str, ...] = ()
    timings: dict[str, float] = field(default_factory=dict)
    worker: str = ""
    cpu_s: dict[str, float] = field(default_factory=dict)
    minor_faults: dict[str, float] = field(default_factory=dict)

    @classmethod
    def failure(
        cls,
        index: int,
        stage: str,
        reason: str,
        timings: dict[str, float],
        worker: str,
        cpu_s: dict[str, float] | None = None,
        minor_faults: dict[str, float] | None = None,
    ) -> FrameOutcome:
        return cls(
            index=index,
            ok=False,
            stage=stage,
            error=reason,
            timings=timings,
            worker=worker,
            cpu_s=cpu_s or {},
            minor_faults=minor_faults or {},
        )

    def joints_array(self) -> np.ndarray:
        """(20, 3) float, world metres, NaN where missing (all NaN for a failed frame)."""
        out = np.full((N_JOINTS, 3), np.nan)
        for j, point in enumerate(self.joints[:N_JOINTS]):
            if point is not None:
                out[j] = point
        return out

    def confidence_array(self) -> np.ndarray:
        """(20,) float; zeros for a failed frame."""
        out = np.zeros(N_JOINTS)
        if self.confidence:
            out[:] = self.confidence[:N_JOINTS]
        return out

    def to_dict(self) -> dict[str, Any]:
        doc = asdict(self)
        doc["joints"] = [list(p) if p is not None else None for p in self.joints]
        doc["confidence"] = list(self.confidence)
        doc["problems"] = list(self.problems)
        return doc

    @classmethod
    def from_dict(cls, doc: Any) -> FrameOutcome:
        if not isinstance(doc, dict):
            raise OutcomeFormatError("a frame outcome is a JSON object")
        try:
            joints = tuple(_point(p) for p in doc.get("joints", []))
            return cls(
                index=int(doc["index"]),
                ok=bool(doc["ok"]),
                stage=str(doc.get("stage", "")),
                error=str(doc.get("error", "")),
                mesh_path=str(doc.get("mesh_path", "")),
                joints=joints,
                confidence=tuple(float(c) for c in doc.get("confidence", [])),
                graph_ok=bool(doc.get("graph_ok", False)),
                problems=tuple(str(p) for p in doc.get("problems", [])),
                timings=_seconds(doc.get("timings", {})),
                worker=str(doc.get("worker", "")),
                cpu_s=_seconds(doc.get("cpu_s", {})),
                minor_faults=_seconds(doc.get("minor_faults", {})),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise OutcomeFormatError(f"not a frame outcome: {exc}") from None


def _seconds(raw: Any) -> dict[str, float]:
    return {str(k): float(v) for k, v in raw.items()}


def _point(raw: Any) -> Point | None:
    if raw is None:
        return None
    x, y, z = (float(v) for v in raw)
    return (x, y, z)


def points_from_array(joints: np.ndarray) -> tuple[Point | None, ...]:
    """joints : (20, 3) float, NaN where missing -> 20 JSON-safe points (None where missing)."""
    out: list[Point | None] = []
    for row in np.asarray(joints, dtype=float).reshape(-1, 3):
        if all(math.isfinite(v) for v in row):
            out.append((float(row[0]), float(row[1]), float(row[2])))
        else:
            out.append(None)
    return tuple(out)


def failure_summary(outcomes: Sequence[FrameOutcome]) -> str:
    """Where the failed frames failed, by stage, with the first reason of the commonest
    stage: ``"30 at reconstruct, first: frame 0: hull_collapsed: ..."``."""
    failed = [o for o in outcomes if not o.ok]
    if not failed:
        return "no frame failed"
    stages = Counter(o.stage or "unknown" for o in failed)
    commonest = stages.most_common(1)[0][0]
    first = next(o for o in failed if (o.stage or "unknown") == commonest)
    counts = ", ".join(f"{n} at {stage}" for stage, n in stages.most_common())
    return f"{counts}; first: frame {first.index}: {first.error}"
