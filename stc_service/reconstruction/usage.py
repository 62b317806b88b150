"""What a stage cost the thread that ran it: wall seconds, CPU seconds, page faults.

A frame's CPU seconds rise when another process competes for the shared cache and memory
bandwidth, but not when the cores are merely oversubscribed (waiting for a core is not
CPU time), so CPU seconds per stage, alone against beside another worker, say where two
workers slow each other down even on a loaded machine (docs/performance.md). Minor page
faults count the fresh pages a stage touches (each one zeroed by the kernel).

Everything is measured on the calling thread (``RUSAGE_THREAD``): a Dask worker runs the
frame on one executor thread, and its event loop's own work is not the frame's.
"""

from __future__ import annotations

import resource
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field


@dataclass(frozen=True)
class ThreadUsage:
    """One reading of the calling thread's clocks and counters."""

    wall_s: float
    cpu_s: float
    minor_faults: int
    major_faults: int

    @classmethod
    def now(cls) -> ThreadUsage:
        usage = resource.getrusage(resource.RUSAGE_THREAD)
        return cls(time.perf_counter(), time.thread_time(), usage.ru_minflt, usage.ru_majflt)

    def since(self, start: ThreadUsage) -> ThreadUsage:
        return ThreadUsage(
            self.wall_s - start.wall_s,
            self.cpu_s - start.cpu_s,
            self.minor_faults - start.minor_faults,
            self.major_faults - start.major_faults,
        )


@dataclass
class StageUsage:
    """Wall seconds, thread CPU seconds and minor page faults, summed by stage name."""

    wall_s: dict[str, float] = field(default_factory=dict)
    cpu_s: dict[str, float] = field(default_factory=dict)
    minor_faults: dict[str, float] = field(default_factory=dict)

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        """Add what the ``with`` block costs to ``name`` (also when it raises)."""
        start = ThreadUsage.now()
        try:
            yield
        finally:
            self.add(name, ThreadUsage.now().since(start))

    def add(self, name: str, used: ThreadUsage) -> None:
        self.wall_s[name] = self.wall_s.get(name, 0.0) + used.wall_s
        self.cpu_s[name] = self.cpu_s.get(name, 0.0) + used.cpu_s
        self.minor_faults[name] = self.minor_faults.get(name, 0.0) + used.minor_faults
