"""The CLI's jobs: ``stc reconstruct``, ``stc process`` and ``stc skeleton``, with progress bars.

Each function runs one job on a :class:`WorkerQueue` (where, and with what progress bar:
:class:`QueueRun`) and returns its :class:`JobSummary`; :func:`format_summary` turns one
into the lines the CLI prints. Bad inputs raise :class:`JobInputError` (and an unreachable scheduler
``ClusterUnavailableError``) before any work starts.
"""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path

from drivers.recording import CaptureFormatError, read_index
from stc_service.jobs.cluster import ClusterConfig
from stc_service.jobs.errors import JobInputError
from stc_service.jobs.events import EventCallback, JobEvent
from stc_service.jobs.meshes import list_mesh_files
from stc_service.jobs.params import LengthUnit, MeshReading, PipelineParams, UpAxis
from stc_service.jobs.queue import JobSummary, WorkerQueue


def _scheduler_address(scheduler: str | None) -> str:
    if scheduler is not None:
        return scheduler
    from stc_service.settings import get_settings

    return get_settings().dask_scheduler


def work_dir_for(out_json: Path) -> Path:
    """Where a command keeps per-frame results beside its skeleton JSON:
    ``skeleton.json`` -> ``skeleton.work/`` (meshes/, frames/, skeleton_<stage>.json)."""
    return (
        out_json.with_suffix(".work")
        if out_json.suffix
        else out_json.with_name(out_json.name + ".work")
    )


@contextmanager
def _progress_bar(enabled: bool, unit: str, desc: str) -> Iterator[EventCallback]:
    """An event callback drawing a tqdm bar of finished frames (on stderr)."""
    from tqdm import tqdm

    with tqdm(total=0, unit=unit, desc=desc, disable=not enabled, dynamic_ncols=True) as bar:
        failed = 0

        def on_event(event: JobEvent) -> None:
            nonlocal failed
            if event.kind == "submitted":
                bar.total = event.total
                bar.refresh()
            elif event.kind in ("frame_done", "frame_error"):
                failed += event.kind == "frame_error"
                bar.update(1)
                if failed:
                    bar.set_postfix(failed=failed)
            elif event.kind == "sequence_started":
                bar.set_description(f"{desc} (sequence)")

        yield on_event


@dataclass(frozen=True)
class QueueRun:
    """How a command runs on the queue.

    workers : processes of the embedded cluster (when no scheduler is named)
    scheduler : Dask scheduler address; None = the ``STC_DASK_SCHEDULER`` setting, "" = an
        embedded cluster
    progress : draw a progress bar of finished frames on stderr
    """

    workers: int = 2
    scheduler: str | None = None
    progress: bool = True

    @contextmanager
    def open(self, unit: str, desc: str) -> Iterator[tuple[WorkerQueue, EventCallback]]:
        """The queue and the progress bar's event callback, both closed on exit."""
        config = ClusterConfig(scheduler=_scheduler_address(self.scheduler), workers=self.workers)
        with WorkerQueue(config) as queue, _progress_bar(self.progress, unit, desc) as on_event:
            yield queue, on_event


def _copy_final(summary: JobSummary, out_json: Path) -> None:
    final = summary.skeleton_paths.get("final")
    if final is not None:
        out_json.parent.mkdir(parents=True, exist_ok=True)
        tmp = out_json.with_name(f".{out_json.name}.tmp")
        shutil.copyfile(final, tmp)
        tmp.replace(out_json)


def _require_capture(capture_dir: Path) -> None:
    """Fail early, with the reason, on a folder that is not a recorded capture."""
    try:
        read_index(capture_dir)
    except CaptureFormatError as exc:
        raise JobInputError(str(exc)) from None


def reconstruct_command(
    capture_dir: Path,
    out_dir: Path,
    run: QueueRun | None = None,
    *,
    follow: bool = True,
    params: PipelineParams | None = None,
) -> JobSummary:
    """``stc reconstruct CAPTURE_DIR -o MESH_DIR``: one PLY per frame set, ``<k:06d>.ply`` in
    ``out_dir`` (world metres), per-frame outcomes in ``out_dir/frames/``.

    follow : a capture still recording is followed until it stops.
    params : reconstruction settings (meshes only: no skeleton is extracted).
    """
    params = replace(params or PipelineParams(), mesh_folder=".", extract_skeleton=False)
    return _capture_job(Path(capture_dir), Path(out_dir), run, "reconstruct", follow, params)


def process_command(
    capture_dir: Path,
    out_json: Path,
    run: QueueRun | None = None,
    *,
    follow: bool = True,
    params: PipelineParams | None = None,
) -> JobSummary:
    """``stc process CAPTURE_DIR -o skeleton.json``: images -> meshes -> final skeleton JSON.

    The meshes, per-frame outcomes and the ``initial`` / ``aligned`` / ``final`` stages are
    kept in :func:`work_dir_for` ``(out_json)``; the final stage is also written to
    ``out_json``.
    """
    out_json = Path(out_json)
    summary = _capture_job(
        Path(capture_dir), work_dir_for(out_json), run, "process", follow, params
    )
    _copy_final(summary, out_json)
    return summary


def _capture_job(
    capture_dir: Path,
    out_dir: Path,
    run: QueueRun | None,
    desc: str,
    follow: bool,
    params: PipelineParams | None,
) -> JobSummary:
    """Process the capture's frame sets on the queue into ``out_dir``."""
    _require_capture(capture_dir)
    with (run or QueueRun()).open("frame", desc) as (queue, on_event):
        return queue.process_capture(capture_dir, out_dir, on_event, params=params, follow=follow)


def skeleton_command(
    mesh_dir: Path,
    fps: float,
    up: UpAxis,
    units: LengthUnit,
    out_json: Path,
    run: QueueRun | None = None,
) -> JobSummary:
    """``stc skeleton MESH_DIR --fps F --up z|y --units m|dm|cm|mm -o skeleton.json``.

    Meshes in name order are frames 0, 1, ...; per-frame outcomes and every stage go to
    :func:`work_dir_for` ``(out_json)``, the final stage to ``out_json``.
    """
    if not fps > 0:
        raise JobInputError(f"--fps must be > 0, got {fps}")
    try:
        reading = MeshReading(up=up, units=units)
    except ValueError as exc:
        raise JobInputError(str(exc)) from None
    list_mesh_files(Path(mesh_dir))
    out_json = Path(out_json)
    params = PipelineParams(mesh_reading=reading)
    with (run or QueueRun()).open("mesh", "skeleton") as (queue, on_event):
        summary = queue.process_meshes(
            Path(mesh_dir), work_dir_for(out_json), fps, on_event, params=params
        )
    _copy_final(summary, out_json)
    return summary


def format_summary(summary: JobSummary, target: Path | None = None) -> list[str]:
    """The lines a command prints: frames, failures (one per frame), timings, where to look."""
    n, failed = summary.n_frames, summary.failed
    head = f"{summary.name}: {n - len(failed)}/{n} frames ok on {summary.workers} workers"
    lines = [f"{head} in {summary.elapsed_s:.1f} s"]
    lines += [f"  frame {o.index}: {o.stage}: {o.error}" for o in failed]
    stages = summary.seconds_by_stage()
    if stages:
        lines.append(
            "  s/frame: " + ", ".join(f"{k} {v:.2f}" for k, v in stages.items() if "." not in k)
        )
    if not summary.ok:
        lines.append(f"  failed: {summary.error}")
    else:
        lines.append(f"  -> {target or summary.out_dir}")
    return lines
