"""The worker queue behind the service's Processor interface (what the API lifespan uses)."""

from __future__ import annotations

import asyncio
import threading
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from stc_service.api.events import Event, EventBus
from stc_service.api.pipeline import ProcessingPipeline
from stc_service.api.schemas import QueueOut
from stc_service.export.ply import write_ply
from stc_service.jobs.cluster import ClusterConfig
from stc_service.jobs.events import JobEvent
from stc_service.jobs.processor import QueueProcessor, create_processor
from stc_service.jobs.protocol import ProcessingJob, Processor
from stc_service.reconstruction.pipeline import ReconstructionParams, fast_params
from stc_service.settings import Settings
from stc_service.skeleton.sequence import SkeletonSequence
from stc_service.store import SequenceKind, SequenceStatus, SequenceStore, SkeletonDocument
from tests.test_jobs_helpers import FAST, FPS, body_sequence, record_capture, small_rig

ENDED = ("sequence_done", "failed")
FRAME_ENDED = ("frame_done", "frame_error")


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


def test_create_processor_follows_the_reconstruction_setting(tmp_path: Path) -> None:
    paths = {}
    for name in ("reference", "fast"):
        processor = create_processor(Settings(data_dir=tmp_path, reconstruction=name))
        paths[name] = processor.params.reconstruction or ReconstructionParams()
        processor.close()
    assert paths["fast"] == fast_params() and paths["reference"] == ReconstructionParams()
    assert (paths["fast"].mesher, paths["fast"].refine) == ("marching", None)
    with pytest.raises(ValidationError, match="reconstruction"):
        Settings(data_dir=tmp_path, reconstruction="quick")


def test_a_streamed_take_reaches_the_event_bus_frame_set_by_frame_set(tmp_path: Path) -> None:
    """A take's frame sets through the service's hand-off (``ProcessingPipeline``) to real
    Dask, one at a time: each is processed before the next is handed over, what the queue
    reports arrives on the bus as it is (with the fields the status page reads), and the
    queue snapshot counts a frame set from when it is handed over until its outcome is in."""
    store = SequenceStore.open(f"sqlite:///{tmp_path / 'stc.db'}", tmp_path / "data")
    sid = store.create(kind=SequenceKind.CAPTURE, status=SequenceStatus.CAPTURING, fps=FPS).id
    record_capture(store.files.capture_dir(sid), 2, small_rig(n_cameras=6, scale=0.0625))
    processor = QueueProcessor(
        ClusterConfig(workers=1), replace(FAST, mesh_folder=".", extract_skeleton=False)
    )
    bus = EventBus()
    pipeline = ProcessingPipeline(store, processor, bus)
    seen: list[Event] = []
    queued_seen: list[int] = []

    async def next_processing(
        events: asyncio.Queue[Event | None], kinds: tuple[str, ...], done: int = 0
    ) -> None:
        """Wait for the queue's event of one of ``kinds`` (with ``done`` frames, if given),
        polling the snapshot meanwhile."""
        while len(queued_seen) < 2400:
            try:
                event = await asyncio.wait_for(events.get(), 0.05)
            except TimeoutError:
                queued_seen.append(pipeline.queue_snapshot().queued)
                continue
            assert event is not None
            seen.append(event)
            data = event.data
            if event.type == "processing" and data["kind"] in kinds and data["done"] >= done:
                return
        raise AssertionError(f"no {kinds} event in 120 s: {seen}")

    async def follow() -> QueueOut:
        bus.bind(asyncio.get_running_loop())
        async with bus.subscribe() as events:
            stream = pipeline.open_stream(sid)
            assert stream is not None
            stream.add(0)
            waiting = pipeline.queue_snapshot()  # the cluster is still starting
            await next_processing(events, FRAME_ENDED, done=1)
            stream.add(1)
            await next_processing(events, FRAME_ENDED, done=2)
            assert not any(e.data.get("kind") in ENDED for e in seen), "ended before the take"
            pipeline.close_stream(sid, stream)
            await next_processing(events, ENDED)
        return waiting

    try:
        waiting = asyncio.run(follow())
        after = pipeline.queue_snapshot()
        record = store.get(sid)
    finally:
        processor.close()
        store.close()
    assert waiting.available and waiting.queued == 1 and waiting.running == 1
    assert max(queued_seen) == 1 and after.queued == 0  # one frame set at a time, then none
    processing = [e.data for e in seen if e.type == "processing"]
    page_reads = {"id", "kind", "done", "total", "stage"}  # stc_service/api/static/app.js
    assert all(d["id"] == sid and page_reads <= d.keys() for d in processing)
    frames = [(d["done"], d["total"]) for d in processing if d["kind"] == "frame_done"]
    assert frames == [(1, 1), (2, 2)]
    kinds = [d["kind"] for d in processing]
    assert "frame_error" not in kinds, processing
    assert kinds.index("sequence_started") < kinds.index("sequence_done") == len(kinds) - 1
    assert "elapsed" in {d["stage"] for d in processing if d["kind"] == "timing"}
    assert {"id": sid, "status": "done"} in [e.data for e in seen if e.type == "sequence"]
    assert record.status is SequenceStatus.DONE and "elapsed" in record.timings
    assert record.progress == {
        "frames": {"done": 2, "total": 2},
        "sequence": {"done": 1, "total": 1},
    }
    meshes = store.files.reconstruction_dir(sid).glob("*.ply")
    assert sorted(p.name for p in meshes) == [f"{k:06d}.ply" for k in range(2)]
