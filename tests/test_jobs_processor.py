"""The worker queue behind the service's Processor interface (what the API lifespan uses)."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np

from stc_service.api.processing import ProcessingEvent, ProcessingJob, Processor
from stc_service.export.ply import write_ply
from stc_service.jobs.cluster import ClusterConfig
from stc_service.jobs.processor import QueueProcessor, create_processor
from stc_service.settings import Settings
from stc_service.skeleton.sequence import SkeletonSequence
from stc_service.store import SkeletonDocument
from tests.test_jobs_helpers import FPS, body_sequence


def test_processor_runs_a_mesh_sequence_and_reports_it(tmp_path: Path) -> None:
    meshes, truth = body_sequence(3)
    mesh_dir = tmp_path / "meshes"
    for k, (vertices, faces) in enumerate(meshes):
        write_ply(mesh_dir / f"{k:06d}.ply", vertices, faces)
    job = ProcessingJob(
        sequence_id="20240101T000000-abcdef",
        capture_dir=None,
        mesh_dir=mesh_dir,
        output_dir=tmp_path / "reconstruction",
        fps=FPS,
        frame_indices=(0, 1, 2),
    )
    events: list[ProcessingEvent] = []
    finished = threading.Event()

    def on_event(event: ProcessingEvent) -> None:
        events.append(event)
        if event.kind == "finished":
            finished.set()

    processor = QueueProcessor(ClusterConfig(workers=1))
    assert isinstance(processor, Processor) and processor.counts().workers == 0  # not started yet
    try:
        processor.submit(job, on_event)
        assert finished.wait(180), "processing did not finish"
        assert processor.counts().workers == 1
    finally:
        processor.close()
    assert events[-1].ok, events[-1].message
    progress = [(e.done, e.total) for e in events if e.kind == "progress" and e.stage == "frames"]
    assert progress == [(1, 3), (2, 3), (3, 3)]
    events_by_stage = {e.stage: e for e in events if e.kind == "skeleton"}
    assert set(events_by_stage) == {"initial", "aligned", "final"}
    for event in events_by_stage.values():  # the store's own model accepts them
        SkeletonDocument.model_validate(event.skeleton)
    final = SkeletonSequence.from_dict(events_by_stage["final"].skeleton).joints
    assert np.linalg.norm(final - truth, axis=-1).mean() < 0.03
    assert {e.stage for e in events if e.kind == "timing"} >= {"skeleton_per_frame", "elapsed"}


def test_create_processor_follows_the_scheduler_setting(tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path, dask_scheduler="tcp://10.0.0.5:8786")
    processor = create_processor(settings)
    assert processor.config.scheduler == "tcp://10.0.0.5:8786" and processor.available
    processor.close()  # never connected: nothing to close
