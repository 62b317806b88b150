"""Whole-pipeline throughput on the worker queue: frames per second with 1 and 2 workers,
and seconds per frame by stage.

    .venv/bin/python benchmarks/bench_pipeline.py [--frames 8] [--cameras 50] [--scale 0.25]
        [--workers 1 2] [--capture DIR] [--source images|meshes]
        [--fast] [--cached-take --format npy|png]

``--source images`` (default) runs the real per-frame task on a recorded capture (read,
reconstruct with its sub-stages, write mesh, initial skeleton); ``--source meshes`` runs the
mesh task on the capture's true meshes (skeleton only). Without ``--capture`` the arm-stretch
action is recorded first on ``--cameras`` cameras of the simulated rig. Each worker count gets
a fresh embedded LocalCluster, warmed up (modules imported on every worker); its start-up
time is printed apart from the job's wall time. The host's other load counts: run it on an
otherwise idle machine for figures to quote; the ratio of worker counts in one run is what
compares. ``--fast`` runs the tasks with ``pipeline.fast_params()``; ``--cached-take`` uses
the take ``bench_fullres.py`` rendered (``fullres_cache.py``, at ``--scale``, its frames
repeated to ``--frames``) instead of recording one, in ``--format``.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from drivers.config import load_rig
from drivers.registry import RigOptions
from drivers.rig import Rig
from drivers.sim.scene import SimOptions
from stc_service.capture.session import run_capture
from stc_service.capture.writer import CaptureWriter
from stc_service.jobs.cluster import ClusterConfig
from stc_service.jobs.params import PipelineParams
from stc_service.jobs.queue import JobSummary, WorkerQueue

REPO = Path(__file__).resolve().parent.parent


def record(out: Path, frames: int, cameras: int, scale: float) -> None:
    config = load_rig(REPO / "rig_config" / "sim-50.yaml", render_scale=scale)
    step = max(1, len(config.cameras) // cameras)
    config = config.model_copy(update={"cameras": config.cameras[::step][:cameras]})
    writer = CaptureWriter(out, config, fps=15.0, frames_planned=frames, action="arm-stretch")
    with Rig.from_config(config, RigOptions(backend_options={"sim": SimOptions()})) as rig:
        summary = run_capture(rig, writer, frames, fps=1000.0)
    cam = config.cameras[0]
    print(
        f"recorded {summary.frames_written} frame sets, {len(config.cameras)} cameras at "
        f"{cam.width}x{cam.height}, in {summary.elapsed_s:.1f} s"
    )


def run(
    capture: Path, workers: int, source: str, work: Path, params: PipelineParams | None = None
) -> tuple[float, JobSummary]:
    start = time.perf_counter()
    with WorkerQueue(ClusterConfig(workers=workers)) as queue:
        missing = {m for names in queue.warm_up().values() for m in names}
        if missing:
            print(f"  missing on the workers: {', '.join(sorted(missing))}")
        up = time.perf_counter() - start
        out = work / f"out-{source}-{workers}"
        if source == "meshes":
            summary = queue.process_meshes(capture / "meshes", out, 15.0)
        else:
            summary = queue.process_capture(capture, out, params=params)
    return up, summary


def report(workers: int, up: float, summary: JobSummary) -> None:
    n, failed = summary.n_frames, len(summary.failed)
    print(f"\n{workers} worker(s): cluster start {up:.1f} s, job {summary.elapsed_s:.1f} s")
    print(
        f"  frames {n} ({failed} failed), throughput {n / summary.elapsed_s:.3f} frames/s, "
        f"{summary.elapsed_s / n:.2f} s/frame wall"
    )
    for stage, seconds in summary.seconds_by_stage().items():
        print(f"  {stage:<28} {seconds:8.3f} s/frame")
    print(f"  {'sequence task (whole take)':<28} {summary.sequence_s:8.3f} s")
    for outcome in summary.failed[:5]:
        print(f"  failed frame {outcome.index}: {outcome.stage}: {outcome.error}")
    if not summary.ok:
        print(f"  no skeleton: {summary.error}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=8)
    parser.add_argument("--cameras", type=int, default=50)
    parser.add_argument("--scale", type=float, default=0.25)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--capture", type=Path, default=None, help="an existing capture")
    parser.add_argument("--source", choices=("images", "meshes"), default="images")
    parser.add_argument("--fast", action="store_true", help="the fast full-resolution path")
    parser.add_argument("--cached-take", action="store_true", help="bench_fullres's take")
    parser.add_argument("--format", choices=("npy", "png"), default="npy")
    args = parser.parse_args()
    params = None
    if args.fast:
        from stc_service.reconstruction.pipeline import fast_params

        params = PipelineParams(reconstruction=fast_params())
    print(f"host: {os.cpu_count()} CPUs")
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        capture = args.capture
        if capture is None and args.cached_take:
            import sys

            sys.path.insert(0, str(REPO / "benchmarks"))
            from fullres_cache import DEFAULT_ROOT, as_capture, render_take

            take = render_take(DEFAULT_ROOT, args.scale, min(args.frames, 2))
            repeat = -(-args.frames // len(take))
            capture = as_capture(
                DEFAULT_ROOT, args.scale, take, work / "capture", "." + args.format, repeat
            )
            print(f"cached take: {args.frames} frame sets at scale {args.scale:g}, {args.format}")
        if capture is None:
            capture = work / "capture"
            record(capture, args.frames, args.cameras, args.scale)
        results = []
        for workers in args.workers:
            up, summary = run(capture, workers, args.source, work, params)
            report(workers, up, summary)
            results.append((workers, summary.n_frames / summary.elapsed_s))
    if len(results) > 1:
        base = results[0][1]
        print("\nspeed-up: " + ", ".join(f"{w} workers x{rate / base:.2f}" for w, rate in results))


if __name__ == "__main__":
    main()
