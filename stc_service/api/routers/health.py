"""GET /healthz and GET /metrics."""

from __future__ import annotations

from fastapi import APIRouter, Response

from stc_service.api.metrics import PROMETHEUS_CONTENT_TYPE, Sample, render
from stc_service.api.schemas import Health
from stc_service.api.state import ReadAuth, StateDep
from stc_service.store import SequenceStatus

router = APIRouter(tags=["service"])


@router.get("/healthz", response_model=Health, summary="Liveness and readiness")
def healthz(state: StateDep) -> Health:
    rig_open = state.rig.is_open
    return Health(
        status="ok" if rig_open else "degraded",
        rig_open=rig_open,
        capturing=state.captures.capturing,
        processing_available=state.pipeline.available,
        event_clients=state.bus.n_clients,
    )


@router.get(
    "/metrics",
    dependencies=[ReadAuth],
    response_class=Response,
    responses={200: {"content": {PROMETHEUS_CONTENT_TYPE: {"schema": {"type": "string"}}}}},
    summary="Prometheus metrics (text format 0.0.4)",
)
def metrics(state: StateDep) -> Response:
    samples: list[Sample] = []
    counts = state.store.counts_by_status()
    for status in SequenceStatus:
        samples.append(
            Sample(
                "stc_sequences",
                "gauge",
                "Sequences in the store, by status.",
                counts[status],
                (("status", status.value),),
            )
        )
    captures = state.captures
    samples += [
        Sample(
            "stc_captures_started_total", "counter", "Captures started.", captures.captures_started
        ),
        Sample(
            "stc_frame_sets_written_total",
            "counter",
            "Frame sets written by captures.",
            captures.frame_sets_written,
        ),
        Sample("stc_capture_active", "gauge", "1 while a capture runs.", int(captures.capturing)),
        Sample("stc_event_clients", "gauge", "Connected /events clients.", state.bus.n_clients),
        Sample("stc_events_published_total", "counter", "Events published.", state.bus.published),
        Sample(
            "stc_events_dropped_total",
            "counter",
            "Events dropped for slow clients.",
            state.bus.dropped,
        ),
    ]
    queue = state.pipeline.queue_snapshot()
    samples += [
        Sample(
            "stc_queue_jobs", "gauge", "Worker queue jobs.", queue.queued, (("state", "queued"),)
        ),
        Sample(
            "stc_queue_jobs", "gauge", "Worker queue jobs.", queue.running, (("state", "running"),)
        ),
        Sample("stc_queue_workers", "gauge", "Workers of the queue.", queue.workers),
    ]
    if state.rig.is_open:
        for cam in state.rig.rig.status():
            labels = (("camera", cam.id),)
            samples += [
                Sample(
                    "stc_camera_frames_grabbed_total",
                    "counter",
                    "Frames grabbed.",
                    cam.frames_grabbed,
                    labels,
                ),
                Sample(
                    "stc_camera_frames_dropped_total",
                    "counter",
                    "Frames dropped.",
                    cam.frames_dropped,
                    labels,
                ),
                Sample(
                    "stc_camera_up",
                    "gauge",
                    "1 unless the camera is disconnected.",
                    int(cam.state != "disconnected"),
                    labels,
                ),
            ]
    samples += state.requests.samples()
    return Response(render(samples), media_type=PROMETHEUS_CONTENT_TYPE)
