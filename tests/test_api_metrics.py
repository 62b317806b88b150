"""The /metrics exposition through prometheus_client: the service's samples, the per-stage
processing-time histograms and the process metrics, read back with prometheus_client's own
text parser; and the real service's /metrics in the same format."""

from __future__ import annotations

from pathlib import Path

from fastapi.testclient import TestClient
from prometheus_client.core import Metric
from prometheus_client.parser import text_string_to_metric_families

from stc_service.api.metrics import Sample, observe_stage_seconds, render
from tests.test_api_helpers import make_app


def _families(text: str) -> dict[str, Metric]:
    return {family.name: family for family in text_string_to_metric_families(text)}


def test_samples_histograms_and_process_metrics_parse_as_prometheus_text() -> None:
    for seconds in (0.02, 0.05, 2.0):
        observe_stage_seconds("hull_per_frame", seconds)
    samples = [
        Sample("stc_queue_jobs", "gauge", "Worker queue jobs.", 3, (("state", "queued"),)),
        Sample("stc_queue_jobs", "gauge", "Worker queue jobs.", 1, (("state", "running"),)),
        Sample(
            "stc_camera_frames_dropped_total",
            "counter",
            "Frames dropped.",
            7,
            (("camera", "cam07"),),
        ),  # fmt: skip
    ]
    families = _families(render(samples))
    queue = families["stc_queue_jobs"]
    assert queue.type == "gauge"
    assert {s.labels["state"]: s.value for s in queue.samples} == {"queued": 3, "running": 1}
    dropped = families["stc_camera_frames_dropped"]
    assert dropped.type == "counter" and dropped.samples[0].value == 7
    stage = families["stc_stage_seconds"]
    assert stage.type == "histogram"
    hull = {s.name + s.labels.get("le", ""): s.value for s in stage.samples
            if s.labels["stage"] == "hull"}  # fmt: skip
    assert hull["stc_stage_seconds_count"] >= 3
    assert hull["stc_stage_seconds_bucket0.03"] >= 1 and hull["stc_stage_seconds_bucket0.1"] >= 2
    assert hull["stc_stage_seconds_sum"] >= 2.07 - 1e-9
    assert families["process_resident_memory_bytes"].samples[0].value > 1e6
    assert "process_cpu_seconds" in families and "python_info" in families


def test_the_service_serves_the_same_exposition(tmp_path: Path) -> None:
    with TestClient(make_app(tmp_path)) as client:
        client.get("/sequences/nope")
        response = client.get("/metrics")
    assert response.status_code == 200
    families = _families(response.text)
    assert families["stc_queue_jobs"].type == "gauge"
    requests = families["stc_http_requests"].samples
    assert any(s.labels["status"] == "404" and s.value == 1 for s in requests)
    assert "process_cpu_seconds" in families and "stc_camera_frames_grabbed" in families
