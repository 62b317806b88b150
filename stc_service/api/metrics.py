"""Prometheus metrics of the service, exposed with ``prometheus_client`` (text format 0.0.4).

The routes collect the service's counters and gauges as ``Sample`` values at scrape time and
``render`` them together with:

* ``stc_stage_seconds`` (histogram, label ``stage``): processing time per frame of each
  pipeline stage (silhouettes, hull, mesh, skeleton, ...), fed by ``observe_stage_seconds``
  from the processing events. The worker queue reports each sequence's mean per-frame time
  of a stage, so one observation is one sequence's mean.
* the process metrics of ``prometheus_client`` (``process_cpu_seconds_total``,
  ``process_resident_memory_bytes``, open file descriptors, ...) and the Python platform info.

Frames captured and dropped per camera are counters (``stc_camera_frames_*_total``): their
``rate()`` is frames per second; the worker queue's depth is ``stc_queue_jobs``.
"""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

from prometheus_client import CollectorRegistry, Histogram, generate_latest
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, Metric
from prometheus_client.platform_collector import PlatformCollector
from prometheus_client.process_collector import ProcessCollector
from prometheus_client.registry import Collector

PROMETHEUS_CONTENT_TYPE = "text/plain; version=0.0.4; charset=utf-8"
STAGE_BUCKETS = (0.003, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0)
"""Seconds per frame: a stage on a 2.2 MP, 50-camera frame set takes 0.01 s to minutes."""

_STAGE_SECONDS = Histogram(
    "stc_stage_seconds",
    "Processing time per frame of a pipeline stage, seconds.",
    ["stage"],
    buckets=STAGE_BUCKETS,
    registry=None,
)
_PROCESS = ProcessCollector(registry=None)
_PLATFORM = PlatformCollector(registry=None)


def observe_stage_seconds(stage: str, seconds: float) -> None:
    """Record one processing time of ``stage`` ('<stage>_per_frame' names are shortened)."""
    if seconds >= 0:
        _STAGE_SECONDS.labels(stage=stage.removesuffix("_per_frame")).observe(seconds)


@dataclass(frozen=True)
class Sample:
    name: str
    kind: str  # counter | gauge
    help: str
    value: float
    labels: tuple[tuple[str, str], ...] = ()


class _SampleCollector(Collector):
    """Samples grouped into one metric family per name (label names from the first)."""

    def __init__(self, samples: Iterable[Sample]) -> None:
        self.samples = list(samples)

    def collect(self) -> Iterator[Metric]:
        by_name: dict[str, list[Sample]] = {}
        for sample in self.samples:
            by_name.setdefault(sample.name, []).append(sample)
        for name, group in by_name.items():
            first = group[0]
            label_names = [k for k, _ in first.labels]
            family: GaugeMetricFamily | CounterMetricFamily
            if first.kind == "counter":
                family = CounterMetricFamily(name, first.help, labels=label_names)
            else:
                family = GaugeMetricFamily(name, first.help, labels=label_names)
            for s in group:
                family.add_metric([v for _, v in s.labels], s.value)
            yield family


def render(samples: Iterable[Sample]) -> str:
    """The exposition text of the samples, the stage histograms and the process metrics."""
    registry = CollectorRegistry(auto_describe=False)
    for collector in (_SampleCollector(samples), _STAGE_SECONDS, _PROCESS, _PLATFORM):
        registry.register(collector)
    return generate_latest(registry).decode("utf-8")


class RequestCounter:
    """HTTP requests by method, route template and status code (thread-safe)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._counts: Counter[tuple[str, str, int]] = Counter()

    def add(self, method: str, route: str, status: int) -> None:
        with self._lock:
            self._counts[(method, route, status)] += 1

    def samples(self) -> list[Sample]:
        with self._lock:
            items = sorted(self._counts.items())
        return [
            Sample(
                "stc_http_requests_total",
                "counter",
                "HTTP requests served, by method, route and status code.",
                float(n),
                (("method", m), ("route", r), ("status", str(s))),
            )
            for (m, r, s), n in items
        ]
