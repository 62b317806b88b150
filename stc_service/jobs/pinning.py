"""One core for each embedded worker process.

A worker runs one frame at a time on one thread. Floating, two workers on two cores lose
time to the scheduler's placement: a frame's thread sleeps briefly (page faults, memory
waits: 1 500 times in one Poisson solve), wakes up on the core the other worker holds and
shares it until the load balancer moves one of them, while the other core idles. Two
single-threaded Poisson solves side by side took 5.0-5.1 s each floating and 4.3-4.4 s
pinned, against 4.5 s alone (docs/performance.md). Pinned, each worker's threads wake up
on their own core.

Only the workers are pinned: the scheduler, the nannies, the API and the capture float, and
with more workers than usable cores nothing is pinned (two workers on one core would share
it for good).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import TYPE_CHECKING

from distributed.diagnostics.plugin import WorkerPlugin

if TYPE_CHECKING:
    from distributed import Worker


def usable_cpus() -> tuple[int, ...]:
    """The cores this process may run on (its affinity), ascending; () where the platform
    cannot say."""
    if not hasattr(os, "sched_getaffinity"):
        return ()
    return tuple(sorted(os.sched_getaffinity(0)))


def pin_process(cpu: int) -> None:
    """Move every thread of this process onto ``cpu``; threads started later inherit it."""
    for tid in os.listdir("/proc/self/task"):
        try:
            os.sched_setaffinity(int(tid), {cpu})
        except (ProcessLookupError, FileNotFoundError):
            continue  # the thread ended meanwhile


class PinToCore(WorkerPlugin):
    """Pins worker ``i`` (LocalCluster names its workers 0, 1, ...) to ``cpus[i]``; a worker
    restarted after a crash keeps its name, so it gets its core back."""

    name = "stc-pin-to-core"

    def __init__(self, cpus: Sequence[int]) -> None:
        self.cpus = tuple(cpus)

    def setup(self, worker: Worker) -> None:
        if isinstance(worker.name, int) and 0 <= worker.name < len(self.cpus):
            pin_process(self.cpus[worker.name])


def core_per_worker(workers: int) -> PinToCore | None:
    """The plugin that gives each of ``workers`` embedded workers its own core, or None where
    there are fewer usable cores than workers (or no affinity to set)."""
    cpus = usable_cpus()
    if not cpus or workers > len(cpus) or not os.path.isdir("/proc/self/task"):
        return None
    return PinToCore(cpus[:workers])
