"""What Dask's own periodic chores cost an embedded cluster: CPU seconds of the main process
(scheduler, nannies, client) and of the worker processes outside their tasks, idle and with
a CPU-bound task on every worker, with Dask's settings (the baseline) and with the
embedded cluster's (``jobs/cluster.QUIET_CHORES``), in the same run.

    .venv/bin/python benchmarks/bench_cluster_chores.py [--workers 2] [--seconds 10]

CPU seconds, not wall: they hardly change with the host's other load. With one frame per
core, every CPU second of chores is taken from the frames (docs/performance.md).
"""

from __future__ import annotations

import argparse
import os
import resource
import time
from dataclasses import dataclass

import psutil

from stc_service.jobs.cluster import ClusterConfig
from stc_service.jobs.queue import WorkerQueue


def spin(cpu_seconds: float) -> float:
    """A task that keeps its thread on the CPU for ``cpu_seconds``; returns them."""
    start = time.thread_time()
    while time.thread_time() - start < cpu_seconds:
        sum(range(1000))
    return time.thread_time() - start


def _main_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


@dataclass(frozen=True)
class Chores:
    """CPU milliseconds per second of wall: main process, workers outside their tasks."""

    idle_main: float
    idle_workers: float
    busy_main: float
    busy_workers: float


def measure(workers: int, seconds: float, quiet: bool) -> Chores:
    with WorkerQueue(ClusterConfig(workers=workers, quiet_chores=quiet)) as queue:
        queue.warm_up()
        procs = [psutil.Process(pid) for pid in queue.client.run(os.getpid).values()]

        def worker_cpu() -> float:
            return sum(p.cpu_times().user + p.cpu_times().system for p in procs)

        time.sleep(2.0)  # start-up settles
        main0, work0, wall0 = _main_cpu(), worker_cpu(), time.perf_counter()
        time.sleep(seconds)
        wall = time.perf_counter() - wall0
        idle_main, idle_workers = (_main_cpu() - main0) / wall, (worker_cpu() - work0) / wall

        main0, work0, wall0 = _main_cpu(), worker_cpu(), time.perf_counter()
        tasks = [
            queue.client.submit(spin, seconds / 2, pure=False, workers=[w])
            for w in queue.client.run(os.getpid)
        ]
        in_tasks = sum(t.result() for t in tasks)
        wall = time.perf_counter() - wall0
        busy_main = (_main_cpu() - main0) / wall
        busy_workers = (worker_cpu() - work0 - in_tasks) / wall
    return Chores(idle_main * 1000, idle_workers * 1000, busy_main * 1000, busy_workers * 1000)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seconds", type=float, default=10.0)
    args = parser.parse_args()
    print(f"host: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}")
    results = {quiet: measure(args.workers, args.seconds, quiet) for quiet in (False, True)}
    print(f"{args.workers} workers, CPU ms per second of wall:")
    print(f"{'':28} {'idle: main':>11} {'workers':>8} {'busy: main':>11} {'workers':>8}")
    for quiet, c in results.items():
        label = "quiet chores" if quiet else "Dask's own (baseline)"
        print(
            f"{label:28} {c.idle_main:11.1f} {c.idle_workers:8.1f} "
            f"{c.busy_main:11.1f} {c.busy_workers:8.1f}"
        )
    base, new = results[False], results[True]
    busy_base = base.busy_main + base.busy_workers
    busy_new = new.busy_main + new.busy_workers
    cores = min(args.workers, os.cpu_count() or 1)
    print(
        f"with a task on every worker the chores take {busy_base / 10 / cores:.1f} % of "
        f"{cores} cores with Dask's settings, {busy_new / 10 / cores:.1f} % quiet "
        f"(x{busy_base / max(busy_new, 1e-9):.1f} less)"
    )


if __name__ == "__main__":
    main()
