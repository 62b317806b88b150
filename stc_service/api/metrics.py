"""Prometheus text exposition (format 0.0.4) of the service's counters and gauges."""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass

PROMETHEUS_CONTENT_TYPE = "text/plain; version=0.0.4; charset=utf-8"


def _escape(value: str) -> str:
    return value.replace("\\", "\\\\").replace("\n", "\\n").replace('"', '\\"')


def _labels(labels: dict[str, str]) -> str:
    if not labels:
        return ""
    inner = ",".join(f'{k}="{_escape(v)}"' for k, v in sorted(labels.items()))
    return "{" + inner + "}"


@dataclass(frozen=True)
class Sample:
    name: str
    kind: str  # counter | gauge
    help: str
    value: float
    labels: tuple[tuple[str, str], ...] = ()


def render(samples: Iterable[Sample]) -> str:
    """Group samples by metric name, each with one HELP and TYPE line."""
    by_name: dict[str, list[Sample]] = {}
    for sample in samples:
        by_name.setdefault(sample.name, []).append(sample)
    lines: list[str] = []
    for name, group in by_name.items():
        lines.append(f"# HELP {name} {group[0].help}")
        lines.append(f"# TYPE {name} {group[0].kind}")
        for s in group:
            lines.append(f"{name}{_labels(dict(s.labels))} {s.value:g}")
    return "\n".join(lines) + "\n"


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
