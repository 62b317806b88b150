"""The worker queue behind the service's Processor interface (what the API lifespan uses)."""

from __future__ import annotations

import asyncio
import threading
from dataclasses import replace
from pathlib import Path

import numpy as np

from stc_service.api.events import Event, EventBus
from stc_service.api.pipeline import ProcessingPipeline
from stc_service.api.schemas import QueueOut
from stc_service.export.ply import write_ply
from stc_service.jobs.cluster import ClusterConfig
from stc_service.jobs.events import JobEvent
from stc_service.jobs.processor import QueueProcessor, create_processor
from stc_service.jobs.protocol import ProcessingJob, Processor
from stc_service.settings import Settings
from stc_service.skeleton.sequence import SkeletonSequence
from stc_service.store import SequenceKind, SequenceStatus, SequenceStore, SkeletonDocument
from tests.test_jobs_helpers import FAST, FPS, body_sequence, record_capture, small_rig

ENDED = ("sequence_done", "failed")


def _job(
    tmp_path: Path,
    capture_dir: Path | None = None,
    mesh_dir: Path | None = None,
    frame_indices: tuple[int, ...] = (),
) -> ProcessingJob:
    return ProcessingJob(
        "20240101T000000-abcdef",
        capture_dir,
        mesh_dir,
        tmp_path / "reconstruction",
        FPS,
        frame_indices,
    )


def test_processor_runs_a_mesh_sequence_and_reports_it(tmp_path: Path) -> None:
    meshes, truth = body_sequence(3)
    mesh_dir = tmp_path / "meshes"
    for k, (vertices, faces) in enumerate(meshes):
        write_ply(mesh_dir / f"{k:06d}.ply", vertices, faces)
    job = _job(tmp_path, mesh_dir=mesh_dir, frame_indices=(0, 1, 2))
    events: list[JobEvent] = []
    finished = threading.Event()

    def on_event(event: JobEvent) -> None:
        events.append(event)
        if event.kind in ENDED:
            finished.set()

    processor = QueueProcessor(ClusterConfig(workers=1))
    assert isinstance(processor, Processor) and processor.counts().workers == 0  # not started yet
    try:
        processor.submit(job, on_event)
        assert finished.wait(180), "processing did not finish"
        assert processor.counts().workers == 1
    finally:
        processor.close()
    assert events[-1].kind == "sequence_done", events[-1].message
    progress = [(e.done, e.total) for e in events if e.kind == "frame_done"]
    assert progress == [(1, 3), (2, 3), (3, 3)]
    by_stage = {e.stage: e.skeleton for e in events if e.kind == "skeleton"}
    assert set(by_stage) == {"initial", "aligned", "final"}
    for sequence in by_stage.values():  # the store's own model accepts them
        assert isinstance(sequence, SkeletonSequence)
        SkeletonDocument.model_validate(sequence.to_dict())
    final = by_stage["final"].joints
    assert np.linalg.norm(final - truth, axis=-1).mean() < 0.03
    assert {e.stage for e in events if e.kind == "timing"} >= {"skeleton_per_frame", "elapsed"}


def test_create_processor_follows_the_scheduler_setting(tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path, dask_scheduler="tcp://10.0.0.5:8786")
    processor = create_processor(settings)
    assert processor.config.scheduler == "tcp://10.0.0.5:8786" and processor.available
    processor.close()  # never connected: nothing to close


def test_a_streamed_take_is_processed_frame_set_by_frame_set(tmp_path: Path) -> None:
    capture = tmp_path / "capture"
    record_capture(capture, 2, small_rig(n_cameras=6, scale=0.0625))
    job = _job(tmp_path, capture_dir=capture)
    events: list[JobEvent] = []
    progressed = threading.Condition()

    def on_event(event: JobEvent) -> None:
        with progressed:
            events.append(event)
            progressed.notify_all()

    def frames_done() -> int:
        done = [e.done for e in events if e.kind == "frame_done"]
        return max(done, default=0)

    processor = QueueProcessor(
        ClusterConfig(workers=1), replace(FAST, mesh_folder=".", extract_skeleton=False)
    )
    try:
        stream = processor.open_stream(job, on_event)
        queued_seen = []
        for k in range(2):  # each frame set is processed before the next one is handed over
            stream.add(k)
            with progressed:
                while not progressed.wait_for(lambda k=k: frames_done() == k + 1, 0.05):
                    queued_seen.append(processor.counts().queued)
                    assert len(queued_seen) < 2400, events
        # while its frame was on the cluster the snapshot counted it
        assert max(queued_seen) == 1 and processor.counts().queued == 0
        assert not any(e.kind in ENDED for e in events), "finished before the take ended"
        stream.close()
        with progressed:
            assert progressed.wait_for(lambda: events[-1].kind in ENDED, 60)
    finally:
        processor.close()
    assert events[-1].kind == "sequence_done", events[-1].message
    assert not [e for e in events if e.kind == "frame_error"], events
    assert sorted(p.name for p in job.output_dir.glob("*.ply")) == [
        f"{k:06d}.ply" for k in range(2)
    ]


def test_job_events_reach_the_event_bus_and_waiting_frames_are_counted(tmp_path: Path) -> None:
    """A take's frame sets through the service's hand-off (``ProcessingPipeline``) to real
    Dask: what the queue reports arrives on the bus as it is, with the fields the status
    page reads, and the queue snapshot counts the frame sets still waiting."""
    store = SequenceStore.open(f"sqlite:///{tmp_path / 'stc.db'}", tmp_path / "data")
    sid = store.create(kind=SequenceKind.CAPTURE, status=SequenceStatus.CAPTURING, fps=FPS).id
    record_capture(store.files.capture_dir(sid), 2, small_rig(n_cameras=6, scale=0.0625))
    processor = QueueProcessor(
        ClusterConfig(workers=1), replace(FAST, mesh_folder=".", extract_skeleton=False)
    )
    bus = EventBus()
    pipeline = ProcessingPipeline(store, processor, bus)

    async def follow() -> tuple[QueueOut, list[Event]]:
        bus.bind(asyncio.get_running_loop())
        seen: list[Event] = []
        async with bus.subscribe() as events:
            stream = pipeline.open_stream(sid)
            assert stream is not None
            stream.add(0)
            stream.add(1)
            waiting = pipeline.queue_snapshot()  # the cluster is still starting
            pipeline.close_stream(sid, stream)
            while True:
                event = await asyncio.wait_for(events.get(), 180)
                assert event is not None
                seen.append(event)
                if event.type == "processing" and event.data["kind"] in ENDED:
                    return waiting, seen

    try:
        waiting, seen = asyncio.run(follow())
        after = pipeline.queue_snapshot()
        record = store.get(sid)
    finally:
        processor.close()
        store.close()
    assert waiting.available and waiting.queued == 2 and waiting.running == 1
    assert after.queued == 0
    assert {"id": sid, "status": "done"} in [e.data for e in seen if e.type == "sequence"]
    processing = [e.data for e in seen if e.type == "processing"]
    page_reads = {"id", "kind", "done", "total", "stage"}  # stc_service/api/static/app.js
    assert all(d["id"] == sid and page_reads <= d.keys() for d in processing)
    frames = [d for d in processing if d["kind"] == "frame_done"]
    assert sorted(d["done"] for d in frames) == [1, 2] and frames[-1]["total"] == 2
    kinds = [d["kind"] for d in processing]
    assert kinds.index("sequence_started") < kinds.index("sequence_done") == len(kinds) - 1
    assert "elapsed" in {d["stage"] for d in processing if d["kind"] == "timing"}
    assert record.status is SequenceStatus.DONE
    assert record.progress == {
        "frames": {"done": 2, "total": 2},
        "sequence": {"done": 1, "total": 1},
    }
    assert "elapsed" in record.timings
