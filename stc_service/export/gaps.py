"""The gap policy of every export: what to do where a take has holes.

A take has two kinds of gaps: *missing samples* (a joint not found in a frame, NaN) and
*missing frames* (frame indices skipped, e.g. dropped frame sets). The policies:

* ``fill`` (default): the temporal model's gap fill — the weighted Whittaker smoother of
  ``skeleton.temporal`` at its gap-filling strength (``GAP_FILL_STRENGTH``), i.e. a discrete
  cubic spline through the measured samples, which it keeps exactly. Missing frames are
  inserted first, so the result has consecutive frames. Before a joint's first and after its
  last measured sample the value is held (a spline would extrapolate a straight line). Filled
  samples get confidence 0 and are marked (``ExportTake.filled``): C3D residual 0 ("modelled"),
  the skeleton JSON's per-frame ``filled`` list, CSV's ``filled`` column, glTF extras. A joint
  never found in the whole take cannot be filled: that is an error.
* ``refuse``: any gap is an error that lists where the gaps are.
* ``split``: each maximal stretch of consecutive, complete frames is its own part (its own
  file); the frames with gaps are left out.
* ``keep``: write the take as it is, gaps marked as missing (csv, trc, c3d, json); formats
  driven by joint rotations (bvh, gltf) refuse it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stc_service.export.checks import ExportError, check_exportable
from stc_service.export.options import GapPolicy
from stc_service.skeleton.joints import JOINT_NAMES, N_JOINTS
from stc_service.skeleton.sequence import SkeletonSequence
from stc_service.skeleton.temporal import GAP_FILL_STRENGTH, whittaker_smooth

FILLED_REASON = "frame missing from the take; filled by the export's gap policy"


@dataclass(frozen=True)
class ExportTake:
    """One part of a take, ready for a format writer.

    sequence : the frames to write
    filled : (T, 20) bool, samples that the gap policy filled (not measured)
    """

    sequence: SkeletonSequence
    filled: np.ndarray

    @classmethod
    def measured(cls, sequence: SkeletonSequence) -> ExportTake:
        """A take with nothing filled."""
        return cls(sequence, np.zeros((sequence.n_frames, N_JOINTS), dtype=bool))


@dataclass(frozen=True)
class GapReport:
    """What the gap policy found and did.

    missing_by_joint : (joint name, count) of samples missing in frames the take has
    missing_frames : inclusive (first, last) frame-index ranges absent from the take
    parts : inclusive (first, last) frame-index range of each part written
    """

    policy: GapPolicy
    missing_by_joint: tuple[tuple[str, int], ...]
    missing_frames: tuple[tuple[int, int], ...]
    parts: tuple[tuple[int, int], ...]

    @property
    def missing_samples(self) -> int:
        return sum(n for _, n in self.missing_by_joint)

    @property
    def n_missing_frames(self) -> int:
        return sum(b - a + 1 for a, b in self.missing_frames)

    @property
    def has_gaps(self) -> bool:
        return bool(self.missing_by_joint or self.missing_frames)

    def describe_gaps(self) -> str:
        """'3 joint positions missing (knee_right 2, head 1) and 2 frames missing (5..6)'."""
        parts = []
        if self.missing_by_joint:
            joints = ", ".join(f"{name} {n}" for name, n in self.missing_by_joint)
            parts.append(f"{self.missing_samples} joint positions missing ({joints})")
        if self.missing_frames:
            ranges = ", ".join(_range_text(a, b) for a, b in self.missing_frames)
            parts.append(f"{self.n_missing_frames} frames missing ({ranges})")
        return " and ".join(parts) if parts else "no gaps"

    def lines(self) -> list[str]:
        """What was done, for a person: empty when the take had no gaps."""
        if not self.has_gaps:
            return []
        if self.policy == "fill":
            return [
                f"gaps filled by the temporal model: {self.describe_gaps()}; the filled "
                "samples have confidence 0 and are marked as filled"
            ]
        if self.policy == "split":
            ranges = ", ".join(_range_text(a, b) for a, b in self.parts)
            return [
                f"gaps: {self.describe_gaps()}; wrote {len(self.parts)} complete part(s): "
                f"frames {ranges}"
            ]
        return [f"gaps kept as missing markers: {self.describe_gaps()}"]


def _range_text(first: int, last: int) -> str:
    return str(first) if first == last else f"{first}..{last}"


def missing_samples(sequence: SkeletonSequence) -> np.ndarray:
    """missing : (T, 20) bool, joints without a finite position."""
    return ~np.isfinite(sequence.joints).all(axis=2)


def missing_frame_ranges(frame_indices: np.ndarray) -> tuple[tuple[int, int], ...]:
    """Inclusive (first, last) ranges of frame indices skipped between frame_indices : (T,)."""
    steps = np.diff(frame_indices)
    starts = np.flatnonzero(steps > 1)
    return tuple((int(frame_indices[i]) + 1, int(frame_indices[i + 1]) - 1) for i in starts)


def gap_report(sequence: SkeletonSequence, policy: GapPolicy) -> GapReport:
    """The gaps of the sequence (nothing written yet: ``parts`` is the whole take)."""
    missing = missing_samples(sequence)
    by_joint = tuple(
        (JOINT_NAMES[j], int(missing[:, j].sum())) for j in range(N_JOINTS) if missing[:, j].any()
    )
    whole = ((int(sequence.frame_indices[0]), int(sequence.frame_indices[-1])),)
    return GapReport(policy, by_joint, missing_frame_ranges(sequence.frame_indices), whole)


def fill_gaps(sequence: SkeletonSequence) -> ExportTake:
    """The take on consecutive frames with every gap filled (see the module docstring)."""
    first = int(sequence.frame_indices[0])
    timeline = np.arange(first, int(sequence.frame_indices[-1]) + 1)
    slots = sequence.frame_indices - first
    joints = np.full((timeline.size, N_JOINTS, 3), np.nan)
    joints[slots] = sequence.joints
    confidence = np.zeros((timeline.size, N_JOINTS))
    confidence[slots] = sequence.confidence
    observed = np.isfinite(joints).all(axis=2)
    never = [JOINT_NAMES[j] for j in range(N_JOINTS) if not observed[:, j].any()]
    if never:
        raise ExportError(
            f"{', '.join(never)} never found in the take, so there is nothing to fill "
            "from; export the take with --gaps keep (csv, trc, c3d, json) or reprocess it"
        )
    spline = whittaker_smooth(joints, observed.astype(float), GAP_FILL_STRENGTH)
    filled_joints = np.where(observed[..., None], joints, spline)
    for j in range(N_JOINTS):
        seen = np.flatnonzero(observed[:, j])
        filled_joints[: seen[0], j] = joints[seen[0], j]
        filled_joints[seen[-1] + 1 :, j] = joints[seen[-1], j]
    inserted = np.setdiff1d(timeline, sequence.frame_indices)
    problems = tuple(sorted(sequence.problems + tuple((int(i), FILLED_REASON) for i in inserted)))
    filled = ~observed
    filled_sequence = SkeletonSequence.from_arrays(
        filled_joints,
        sequence.fps,
        sequence.stage,
        np.where(filled, 0.0, confidence),
        timeline,
        problems,
    )
    return ExportTake(filled_sequence, filled)


def split_complete(sequence: SkeletonSequence) -> list[ExportTake]:
    """Each maximal run of consecutive frames with every joint present, as its own take."""
    complete = np.isfinite(sequence.joints).all(axis=(1, 2))
    parts: list[ExportTake] = []
    start = None
    for i in range(sequence.n_frames + 1):
        continues = (
            i < sequence.n_frames
            and complete[i]
            and start is not None
            and sequence.frame_indices[i] == sequence.frame_indices[i - 1] + 1
        )
        if continues:
            continue
        if start is not None:
            parts.append(ExportTake.measured(_slice(sequence, start, i)))
            start = None
        if i < sequence.n_frames and complete[i]:
            start = i
    return parts


def _slice(sequence: SkeletonSequence, start: int, stop: int) -> SkeletonSequence:
    indices = sequence.frame_indices[start:stop]
    first, last = int(indices[0]), int(indices[-1])
    return SkeletonSequence(
        sequence.joints[start:stop],
        sequence.confidence[start:stop],
        sequence.fps,
        sequence.stage,
        indices,
        tuple(p for p in sequence.problems if first <= p[0] <= last),
    )


def apply_gap_policy(
    sequence: SkeletonSequence, policy: GapPolicy, format_label: str, needs_complete: bool
) -> tuple[list[ExportTake], GapReport]:
    """The parts to write under ``policy`` and a report of the gaps; ExportError where the
    policy forbids what the take has (or the format cannot hold what the policy leaves)."""
    check_exportable(sequence, format_label)
    report = gap_report(sequence, policy)
    if not report.has_gaps:
        return [ExportTake.measured(sequence)], report
    alternatives = "--gaps fill (the temporal model fills them) or --gaps split (each complete "
    alternatives += "stretch to its own file)"
    if policy == "refuse":
        raise ExportError(
            f"{format_label} export with --gaps refuse: the take has gaps: "
            f"{_examples(sequence, report)}; use {alternatives}"
        )
    if policy == "keep":
        if needs_complete:
            raise ExportError(
                f"{format_label} stores joint rotations and cannot leave gaps, but the take "
                f"has {_examples(sequence, report)}; use {alternatives}"
            )
        return [ExportTake.measured(sequence)], report
    if policy == "fill":
        take = fill_gaps(sequence)
        return [take], report
    parts = split_complete(sequence)
    if not parts:
        raise ExportError(
            f"{format_label} export with --gaps split: no frame of the take has every joint "
            f"({report.describe_gaps()}); use --gaps fill"
        )
    ranges = tuple(
        (int(p.sequence.frame_indices[0]), int(p.sequence.frame_indices[-1])) for p in parts
    )
    return parts, GapReport(policy, report.missing_by_joint, report.missing_frames, ranges)


def _examples(sequence: SkeletonSequence, report: GapReport) -> str:
    """The report's description with the first few missing samples by frame."""
    missing = missing_samples(sequence)
    frames, joints = np.nonzero(missing)
    text = report.describe_gaps()
    if frames.size:
        examples = ", ".join(
            f"frame {int(sequence.frame_indices[f])} {JOINT_NAMES[j]}"
            for f, j in zip(frames[:3], joints[:3], strict=True)
        )
        text += f"; e.g. {examples}" + (", ..." if frames.size > 3 else "")
    return text
