"""Whole-pipeline throughput on the worker queue: frames per second with 1 and 2 workers,
and seconds per frame by stage.

    .venv/bin/python benchmarks/bench_pipeline.py [--frames 8] [--cameras 50] [--scale 0.25]
        [--workers 1 2] [--capture DIR] [--source images|meshes]
        [--fast] [--cached-take --format npy|png] [--worker-env NAME=VALUE ...]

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

Beside the wall clock it prints what a loaded machine does not blur: each stage's CPU seconds
per frame on the thread that ran it (mean over the frames, each worker's first left out: it
builds what is kept across frames, and is printed apart), alone (one worker) and beside the
other worker (two), their ratio (the contention factor: CPU time rises under cache and
memory contention, not when cores are merely shared), minor page faults per frame, each
worker's median, and the CPU seconds per frame of the main process (scheduler, nannies,
client) and of the workers' processes outside the frames' threads (event loop).
``--worker-env`` adds variables to the workers' environment (to try allocator settings,
say); ``--baseline-chores`` also runs each worker count with Dask's own periodic chores,
``--baseline-floating`` with the workers not pinned to cores (``jobs/pinning.py``).
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

import psutil

from drivers.config import load_rig
from drivers.registry import RigOptions
from drivers.rig import Rig
from drivers.sim.scene import SimOptions
from stc_service.capture.session import run_capture
from stc_service.capture.writer import CaptureWriter
from stc_service.jobs.cluster import ClusterConfig
from stc_service.jobs.outcome import FrameOutcome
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


@dataclass(frozen=True)
class ProcessCpu:
    """CPU seconds over one job. main : this process (scheduler, nannies, client, their
    threads); workers : the worker processes, all threads; others : other child processes;
    threads : by thread name (digits dropped) over this process and the workers."""

    main: float
    workers: float
    others: float
    threads: dict[str, float]


def _python_threads() -> dict[int, str]:
    """This process's Python threads: native thread id -> name, digits dropped."""
    import threading

    return {
        t.native_id: "".join(c for c in t.name if not c.isdigit()).strip("-_ ")
        for t in threading.enumerate()
        if t.native_id is not None
    }


def _thread_cpu(
    names: dict[int, dict[int, str]],
) -> dict[tuple[int, int], tuple[str, float]]:
    """(pid, thread id) -> (name, CPU seconds so far) for every thread of the processes in
    ``names`` (pid -> native thread id -> Python name; other threads are native ones)."""
    out = {}
    for pid, known in names.items():
        try:
            threads = psutil.Process(pid).threads()
        except psutil.Error:
            continue
        tag = "main process" if pid == os.getpid() else "worker"
        for thread in threads:
            name = known.get(thread.id, "native")
            out[(pid, thread.id)] = (f"{tag}: {name}", thread.user_time + thread.system_time)
    return out


def _cpu_of(pids: list[int]) -> dict[int, float]:
    out = {}
    for pid in pids:
        try:
            times = psutil.Process(pid).cpu_times()
        except psutil.Error:
            continue
        out[pid] = times.user + times.system
    return out


def _main_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def run(
    capture: Path,
    workers: int,
    source: str,
    work: Path,
    params: PipelineParams | None = None,
    quiet_chores: bool = True,
    pin_workers: bool = True,
) -> tuple[float, JobSummary, ProcessCpu]:
    start = time.perf_counter()
    config = ClusterConfig(workers=workers, quiet_chores=quiet_chores, pin_workers=pin_workers)
    with WorkerQueue(config) as queue:
        missing = {m for names in queue.warm_up().values() for m in names}
        if missing:
            print(f"  missing on the workers: {', '.join(sorted(missing))}")
        up = time.perf_counter() - start
        worker_pids = set(queue.client.run(os.getpid).values())
        children = [p.pid for p in psutil.Process().children(recursive=True)]
        unnamed = dict.fromkeys([os.getpid(), *worker_pids], dict[int, str]())
        before, main_before = _cpu_of(children), _main_cpu()
        threads_before = _thread_cpu(unnamed)
        out = work / f"out-{source}-{workers}-{quiet_chores}-{pin_workers}"
        if source == "meshes":
            summary = queue.process_meshes(capture / "meshes", out, 15.0)
        else:
            summary = queue.process_capture(capture, out, params=params)
        main = _main_cpu() - main_before
        after = _cpu_of(children)
        # named after the job: a worker starts its executor thread with its first task
        names = {os.getpid(): _python_threads()}
        for pid, threads in zip(
            queue.client.run(os.getpid).values(),
            queue.client.run(_python_threads).values(),
            strict=True,
        ):
            names[pid] = threads
        threads_after = _thread_cpu(names)
    used = {pid: after[pid] - before[pid] for pid in after if pid in before}
    by_name: dict[str, float] = {}
    for key, (name, seconds) in threads_after.items():
        by_name[name] = by_name.get(name, 0.0) + seconds - threads_before.get(key, (name, 0.0))[1]
    cpu = ProcessCpu(
        main=main,
        workers=sum(v for pid, v in used.items() if pid in worker_pids),
        others=sum(v for pid, v in used.items() if pid not in worker_pids),
        threads=by_name,
    )
    return up, summary, cpu


def report_cpu(summary: JobSummary, cpu: ProcessCpu) -> None:
    """Each stage's mean thread CPU and page faults per frame; the processes' CPU."""
    n = max(summary.n_frames, 1)
    faults = summary_faults(steady(summary))
    print(
        "  CPU s per frame on the frame's thread, minor page faults per frame (means, each "
        "worker's first frame left out):"
    )
    for stage, seconds in steady(summary).cpu_seconds_by_stage(statistics.fmean).items():
        print(f"    {stage:<26} {seconds:8.3f} s   {faults.get(stage, 0.0):10.0f} faults")
    frame_cpu = sum(o.cpu_s.get("total", 0.0) for o in summary.outcomes)
    print(
        f"  main process (scheduler, nannies, client) {cpu.main / n:.3f} CPU s per frame; "
        f"worker processes outside the frames' threads {(cpu.workers - frame_cpu) / n:.3f}; "
        f"other child processes {cpu.others / n:.3f}"
    )
    first: dict[str, FrameOutcome] = {}
    for outcome in summary.outcomes:
        if outcome.worker not in first or outcome.index < first[outcome.worker].index:
            first[outcome.worker] = outcome
    later = [o.cpu_s.get("total", 0.0) for o in summary.outcomes if o not in first.values()]
    if later:
        firsts = ", ".join(f"{o.cpu_s.get('total', 0.0):.2f}" for o in first.values())
        print(
            f"  each worker's first frame (builds the kept projections): {firsts} CPU s, "
            f"the others {statistics.median(later):.2f} (median)"
        )
    by_worker: dict[str, list[float]] = {}
    for outcome in summary.outcomes:
        by_worker.setdefault(outcome.worker, []).append(outcome.cpu_s.get("total", 0.0))
    print(
        "  per worker, CPU s per frame (median, frames): "
        + ", ".join(
            f"{name.rsplit(':', 1)[-1]} {statistics.median(v):.3f} ({len(v)})"
            for name, v in sorted(by_worker.items())
        )
    )
    busiest = sorted(cpu.threads.items(), key=lambda item: -item[1])[:6]
    print("  by thread, CPU s per frame: " + ", ".join(f"{k} {v / n:.3f}" for k, v in busiest))


def steady(summary: JobSummary) -> JobSummary:
    """The job without each worker's first frame (which builds what is kept across frames),
    when there are other frames."""
    first: dict[str, int] = {}
    for outcome in summary.outcomes:
        first[outcome.worker] = min(first.get(outcome.worker, outcome.index), outcome.index)
    later = tuple(o for o in summary.outcomes if first[o.worker] != o.index)
    return replace(summary, outcomes=later) if later else summary


def summary_faults(summary: JobSummary) -> dict[str, float]:
    values: dict[str, list[float]] = {}
    for outcome in summary.outcomes:
        for stage, count in outcome.minor_faults.items():
            values.setdefault(stage, []).append(count)
    return {stage: statistics.fmean(v) for stage, v in values.items()}


def report_contention(alone: JobSummary, beside: JobSummary) -> None:
    """Mean thread CPU per frame and stage with two workers over that with one."""
    one = steady(alone).cpu_seconds_by_stage(statistics.fmean)
    two = steady(beside).cpu_seconds_by_stage(statistics.fmean)
    print(
        "\ncontention (mean CPU s per frame, first frames left out: one worker alone -> "
        "each of two workers):"
    )
    for stage in one:
        if stage in two and one[stage] > 0.005:
            ratio = two[stage] / one[stage]
            print(f"  {stage:<28} {one[stage]:7.3f} -> {two[stage]:7.3f}  x{ratio:.3f}")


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
    parser.add_argument("--worker-env", nargs="*", default=[], metavar="NAME=VALUE")
    parser.add_argument(
        "--baseline-chores",
        action="store_true",
        help="also run each worker count with Dask's own periodic chores (the baseline)",
    )
    parser.add_argument(
        "--baseline-floating",
        action="store_true",
        help="also run each worker count with the workers not pinned to cores (the baseline)",
    )
    args = parser.parse_args()
    if args.worker_env:
        import dask

        extra = dict(item.split("=", 1) for item in args.worker_env)
        environ = dict(dask.config.get("distributed.nanny.pre-spawn-environ", {}))
        dask.config.set({"distributed.nanny.pre-spawn-environ": {**environ, **extra}})
        print(f"worker environment adds {extra}")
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
        shipped = "quiet chores, pinned workers"
        runs = [(False, True, "Dask's own chores (baseline)")] if args.baseline_chores else []
        if args.baseline_floating:
            runs.append((True, False, "floating workers (baseline)"))
        runs.append((True, True, shipped))
        rates: dict[str, float] = {}
        for quiet, pinned, label in runs:
            results = []
            for workers in args.workers:
                up, summary, cpu = run(capture, workers, args.source, work, params, quiet, pinned)
                print(f"\n[{label}]", end="")
                report(workers, up, summary)
                report_cpu(summary, cpu)
                results.append((workers, summary))
            if len(results) > 1:
                report_contention(results[0][1], results[-1][1])
                base = results[0][1].n_frames / results[0][1].elapsed_s
                print(
                    f"\nspeed-up (wall, {label}): "
                    + ", ".join(
                        f"{w} workers x{s.n_frames / s.elapsed_s / base:.2f}" for w, s in results
                    )
                )
            last = results[-1][1]
            rates[label] = last.n_frames / last.elapsed_s
        for label, rate in rates.items():
            if label != shipped:
                print(
                    f"{shipped} against {label}, {args.workers[-1]} workers: "
                    f"x{rates[shipped] / rate:.2f} throughput (wall)"
                )


if __name__ == "__main__":
    main()
