"""The work itself: one frame (images -> mesh -> initial skeleton), one imported mesh, one
sequence (alignment + temporal adjustment). Plain functions: Dask runs them on its workers,
the CLI and the tests may call them directly.

A frame task never raises for a bad frame: every failure comes back as a
:class:`FrameOutcome` with ``ok=False``, the stage and the reason. It is idempotent: its
files (the mesh and ``frames/<k:06d>.json``) are written atomically under names fixed by
the frame index, so a re-run after a worker died overwrites them and never duplicates.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TypeVar

import numpy as np

from stc_service.jobs import stages
from stc_service.jobs.capture_io import CaptureFrame, open_capture
from stc_service.jobs.meshes import is_visual_hull, read_mesh
from stc_service.jobs.outcome import FrameOutcome, points_from_array
from stc_service.jobs.outputs import JobOutputs
from stc_service.jobs.params import PipelineParams
from stc_service.reconstruction.pipeline import FrameMesh, reconstruct_frame
from stc_service.reconstruction.usage import StageUsage, ThreadUsage
from stc_service.skeleton.initial import InitialParams
from stc_service.skeleton.sequence import SkeletonSequence

log = logging.getLogger(__name__)

T = TypeVar("T")


class _StageFailedError(Exception):
    def __init__(self, stage: str, reason: str) -> None:
        super().__init__(f"{stage}: {reason}")
        self.stage = stage
        self.reason = reason


def _timed(stage: str, usage: StageUsage, run: Callable[[], T]) -> T:
    """Run one stage, record its seconds (wall and CPU) and page faults, and turn any
    exception into a stage failure."""
    try:
        with usage.stage(stage):
            return run()
    except _StageFailedError:
        raise
    except Exception as exc:  # noqa: BLE001 -- a bad frame must never fail the sequence
        raise _StageFailedError(stage, stages.describe_failure(exc)) from exc


def worker_name() -> str:
    """The Dask worker running this task (its address), or ``local`` outside a worker."""
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return "local"


def _skeleton_outcome(
    index: int,
    mesh: tuple[np.ndarray, np.ndarray],
    mesh_path: str,
    facing: np.ndarray,
    params: InitialParams | None,
    usage: StageUsage,
    worker: str,
    noted: tuple[str, ...] = (),
) -> FrameOutcome:
    """Run the initial skeleton on ``mesh`` (vertices (V, 3), faces (F, 3)) and wrap it up;
    ``noted`` are earlier stages' remarks, kept in ``problems`` before the extractor's."""
    vertices, faces = mesh
    skeleton = _timed(
        "skeleton",
        usage,
        lambda: stages.extract_skeleton(vertices, faces, facing, params),
    )
    return FrameOutcome(
        index=index,
        ok=True,
        mesh_path=mesh_path,
        joints=points_from_array(skeleton.joints),
        confidence=tuple(float(c) for c in np.nan_to_num(skeleton.confidence)),
        graph_ok=bool(skeleton.graph_ok),
        problems=noted + tuple(skeleton.problems),
        timings=usage.wall_s,
        worker=worker,
        cpu_s=usage.cpu_s,
        minor_faults=usage.minor_faults,
    )


def _failed(index: int, failed: _StageFailedError, usage: StageUsage, worker: str) -> FrameOutcome:
    return FrameOutcome.failure(
        index, failed.stage, failed.reason, usage.wall_s, worker, usage.cpu_s, usage.minor_faults
    )


def _finish(outputs: JobOutputs, outcome: FrameOutcome, started: ThreadUsage) -> FrameOutcome:
    used = ThreadUsage.now().since(started)
    outcome.timings["total"] = used.wall_s
    outcome.cpu_s["total"] = used.cpu_s
    outcome.minor_faults["total"] = float(used.minor_faults)
    try:
        outputs.write_outcome(outcome)
    except OSError as exc:
        log.error("frame %d: outcome not written to %s: %s", outcome.index, outputs.root, exc)
        return FrameOutcome.failure(
            outcome.index,
            "write_outcome",
            f"cannot write the outcome: {exc}",
            outcome.timings,
            outcome.worker,
            outcome.cpu_s,
            outcome.minor_faults,
        )
    return outcome


def mesh_problems(frame: CaptureFrame, mesh: FrameMesh) -> tuple[str, ...]:
    """What the reading and the reconstruction noted about the views of one frame set:
    files skipped, views missing or dropped, silhouettes cut off by the image border."""
    stats = mesh.stats
    problems = [f"view {cam} dropped: {why}" for cam, why in frame.unreadable.items()]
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


def frame_task(capture_dir: str, index: int, out_dir: str, params: PipelineParams) -> FrameOutcome:
    """Images of frame ``index`` of a recorded capture -> mesh PLY + initial skeleton.

    Writes ``<mesh_folder>/<index:06d>.ply`` (world metres) and ``frames/<index:06d>.json``
    (the outcome) under ``out_dir``; returns the outcome.
    """
    started = ThreadUsage.now()
    usage = StageUsage()
    worker = worker_name()
    outputs = JobOutputs(Path(out_dir), params.mesh_folder)
    try:
        strict = params.reconstruction is not None and params.reconstruction.on_bad_view == "fail"
        frame = _timed(
            "read",
            usage,
            lambda: open_capture(Path(capture_dir)).frame(index, "fail" if strict else "skip"),
        )
        views = (frame.images, frame.backgrounds, frame.cameras)
        settings = frame.params_for(params.reconstruction)  # in the capture's own volume
        mesh = _timed("reconstruct", usage, lambda: reconstruct_frame(*views, settings))
        for name, seconds in mesh.timings.items():
            if name != "total":
                usage.wall_s[f"reconstruct.{name}"] = float(seconds)
                usage.cpu_s[f"reconstruct.{name}"] = float(mesh.cpu_s.get(name, 0.0))
                usage.minor_faults[f"reconstruct.{name}"] = float(mesh.minor_faults.get(name, 0))
        noted = mesh_problems(frame, mesh)
        mesh_path = ""
        if params.keep_meshes:
            written = _timed(
                "write_mesh", usage, lambda: outputs.write_mesh(index, mesh.vertices, mesh.faces)
            )
            mesh_path = str(written)
        if params.extract_skeleton:
            facing = np.asarray(params.facing or frame.facing, dtype=np.float64)
            outcome = _skeleton_outcome(
                index,
                (mesh.vertices, mesh.faces),
                mesh_path,
                facing,
                params.skeleton_for("hull"),
                usage,
                worker,
                noted,
            )
        else:
            outcome = FrameOutcome(
                index,
                ok=True,
                mesh_path=mesh_path,
                problems=noted,
                timings=usage.wall_s,
                worker=worker,
                cpu_s=usage.cpu_s,
                minor_faults=usage.minor_faults,
            )
    except _StageFailedError as failed:
        outcome = _failed(index, failed, usage, worker)
    return _finish(outputs, outcome, started)


def mesh_task(mesh_path: str, index: int, out_dir: str, params: PipelineParams) -> FrameOutcome:
    """One imported mesh file (``params.mesh_reading`` says its axes and units) -> skeleton.

    Writes ``frames/<index:06d>.json`` under ``out_dir``; the mesh itself is not copied.
    """
    started = ThreadUsage.now()
    usage = StageUsage()
    worker = worker_name()
    outputs = JobOutputs(Path(out_dir), params.mesh_folder)
    try:
        vertices, faces = _timed(
            "read", usage, lambda: read_mesh(Path(mesh_path), params.mesh_reading)
        )
        facing = np.asarray(params.facing or stages.DEFAULT_FACING, dtype=np.float64)
        outcome = _skeleton_outcome(
            index,
            (vertices, faces),
            str(mesh_path),
            facing,
            params.skeleton_for("hull" if is_visual_hull(Path(mesh_path)) else "surface"),
            usage,
            worker,
        )
    except _StageFailedError as failed:
        outcome = _failed(index, failed, usage, worker)
    return _finish(outputs, outcome, started)


LOST_FRAME = "no outcome for this frame index (lost between the frame tasks and the sequence)"


def sequence_task(
    outcomes: Sequence[FrameOutcome], fps: float, params: PipelineParams
) -> dict[str, SkeletonSequence]:
    """Every frame's outcome -> the ``initial``, ``aligned`` and ``final`` skeleton sequences.

    Frames are ordered by index (one per index: the last outcome of an index wins). A failed
    frame stays in the sequence with no joints and confidence 0: the temporal adjustment
    fills it, and it is listed in ``problems``. So does an index between the first and the
    last that has no outcome at all (a lost frame), so that frames stay 1/fps apart.
    Raises ``ValueError`` when no frame produced a skeleton (there is nothing to adjust).
    """
    by_index = {o.index: o for o in outcomes}
    if not by_index:
        raise ValueError("no frame outcomes: nothing to build a skeleton sequence from")
    for k in range(min(by_index), max(by_index)):
        if k not in by_index:
            by_index[k] = FrameOutcome.failure(k, "lost", LOST_FRAME, {}, "")
    ordered = [by_index[k] for k in sorted(by_index)]
    indices = np.array([o.index for o in ordered], dtype=np.int64)
    joints = np.stack([o.joints_array() for o in ordered])
    confidence = np.stack([o.confidence_array() for o in ordered])
    problems = tuple(
        (o.index, f"{o.stage}: {o.error}" if not o.ok else "; ".join(o.problems))
        for o in ordered
        if not o.ok or o.problems
    )
    if not np.isfinite(joints).all(axis=-1).any():
        reasons = "; ".join(f"{k}: {r}" for k, r in problems[:5])
        raise ValueError(f"no frame produced a skeleton ({reasons})")

    initial = SkeletonSequence.from_arrays(joints, fps, "initial", confidence, indices, problems)
    aligned_joints, aligned_conf = stages.align(joints, confidence, params.align)
    aligned = SkeletonSequence.from_arrays(
        aligned_joints, fps, "aligned", aligned_conf, indices, problems
    )
    final_joints, final_conf = stages.adjust(aligned_joints, aligned_conf, params.temporal)
    final = SkeletonSequence.from_arrays(final_joints, fps, "final", final_conf, indices, problems)
    return {"initial": initial, "aligned": aligned, "final": final}
