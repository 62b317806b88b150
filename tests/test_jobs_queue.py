"""The worker queue on an embedded LocalCluster: every frame once, worker deaths, following a
capture that is still recording, picking up stored results after a restart."""

from __future__ import annotations

import json
import threading
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from drivers.recording import CaptureLayout, read_index
from stc_service.export.provenance import calibration_identity
from stc_service.jobs.cluster import ClusterConfig
from stc_service.jobs.events import JobEvent
from stc_service.jobs.params import MeshReading, PipelineParams
from stc_service.jobs.queue import WorkerQueue
from tests.test_jobs_helpers import (
    FPS,
    body_sequence,
    dying_task,
    record_capture,
    small_rig,
    truth_mesh_task,
    write_mesh_folder,
)


@pytest.fixture(scope="module")
def queue() -> WorkerQueue:
    with WorkerQueue(ClusterConfig(workers=2)) as q:
        yield q


@pytest.fixture(scope="module")
def mesh_folder(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, np.ndarray]:
    meshes, truth = body_sequence(4)
    folder = tmp_path_factory.mktemp("meshes")
    write_mesh_folder(folder, meshes, units="mm", up="y", obj_every=2)
    return folder, truth


def test_mesh_sequence_every_frame_exactly_once(
    queue: WorkerQueue, mesh_folder: tuple[Path, np.ndarray], tmp_path: Path
) -> None:
    folder, truth = mesh_folder
    events: list[JobEvent] = []
    params = PipelineParams(mesh_reading=MeshReading(up="y", units="mm"))
    summary = queue.process_meshes(folder, tmp_path / "out", FPS, events.append, params=params)

    assert summary.ok, summary.error
    assert [o.index for o in summary.outcomes] == list(range(4))
    assert all(o.ok for o in summary.outcomes), [o.error for o in summary.outcomes]
    done = Counter(e.frame for e in events if e.kind == "frame_done")
    assert done == dict.fromkeys(range(4), 1)
    kinds = [e.kind for e in events]
    assert kinds[-1] == "sequence_done" and kinds.index("sequence_started") > max(
        k for k, kind in enumerate(kinds) if kind in ("frame_done", "frame_error")
    )
    assert events[-1].done == events[-1].total == 4
    assert {e.stage for e in events if e.kind == "skeleton"} == {"initial", "aligned", "final"}
    assert sorted(p.name for p in (tmp_path / "out" / "frames").iterdir()) == [
        f"{k:06d}.json" for k in range(4)
    ]
    for stage in ("initial", "aligned", "final"):
        doc = json.loads((tmp_path / "out" / f"skeleton_{stage}.json").read_text())
        assert doc["stage"] == stage and len(doc["frames"]) == 4
    final = summary.sequences["final"].joints
    mpjpe = np.linalg.norm(final - truth, axis=-1).mean()
    assert mpjpe < 0.03, f"final MPJPE {mpjpe:.3f} m on the true meshes"
    assert summary.workers == 2


def test_restart_reuses_stored_frames(
    queue: WorkerQueue, mesh_folder: tuple[Path, np.ndarray], tmp_path: Path
) -> None:
    folder, _ = mesh_folder
    params = PipelineParams(mesh_reading=MeshReading(up="y", units="mm"))
    first = queue.process_meshes(folder, tmp_path / "out", FPS, params=params)
    # the service stopped after two frames: drop the others' results
    for k in (2, 3):
        (tmp_path / "out" / "frames" / f"{k:06d}.json").unlink()
    events: list[JobEvent] = []
    second = queue.process_meshes(
        folder, tmp_path / "out", FPS, events.append, params=params, reuse_finished=True
    )
    reused = sorted(e.frame for e in events if e.kind == "frame_done" and e.message == "reused")
    assert reused == [0, 1]
    assert second.outcomes[:2] == first.outcomes[:2]  # read back, not recomputed
    assert [o.index for o in second.outcomes] == list(range(4))
    assert np.allclose(second.sequences["final"].joints, first.sequences["final"].joints)


def test_a_frame_that_kills_its_workers_is_recorded(tmp_path: Path) -> None:
    events: list[JobEvent] = []
    with WorkerQueue(ClusterConfig(workers=2, allowed_failures=1)) as q:
        job = q.start_job(
            "dying",
            tmp_path,
            FPS,
            dying_task,
            str,
            PipelineParams(extract_skeleton=False),
            events.append,
        )
        for k in range(4):
            job.submit(k)
        assert not job.submit(2), "a frame queued twice must not run twice"
        job.close_submissions()
        summary = job.wait(timeout_s=120)
    assert [o.index for o in summary.outcomes] == [0, 1, 2, 3]
    dead = summary.outcomes[1]
    assert not dead.ok and dead.stage == "worker" and "KilledWorker" in dead.error
    assert all(o.ok for o in summary.outcomes if o.index != 1), [
        (o.index, o.error) for o in summary.outcomes
    ]
    errors = [e for e in events if e.kind == "frame_error"]
    assert [(e.frame, e.stage) for e in errors] == [(1, "worker")]


def test_frames_are_processed_while_the_capture_records(queue: WorkerQueue, tmp_path: Path) -> None:
    capture = tmp_path / "capture"
    rig = small_rig(n_cameras=3, scale=0.0625)
    recorder = threading.Thread(target=record_capture, args=(capture, 5, rig))
    status_at_submit: list[str] = []

    def on_event(event: JobEvent) -> None:
        if event.kind == "submitted":
            status_at_submit.append(read_index(capture).status)

    recorder.start()
    try:
        while not CaptureLayout(capture).has_index:
            recorder.join(0.05)
        summary = queue.process_capture(
            capture, tmp_path / "out", on_event, follow=True, task=truth_mesh_task, timeout_s=240
        )
    finally:
        recorder.join()
    assert read_index(capture).status == "complete"
    assert [o.index for o in summary.outcomes] == list(range(5))
    assert all(o.ok for o in summary.outcomes), [o.error for o in summary.outcomes]
    assert len(status_at_submit) == 5
    assert "capturing" in status_at_submit, "no frame was queued before the capture ended"
    assert summary.ok and summary.sequences["final"].n_frames == 5


def test_the_job_skeleton_files_name_the_sequence_and_its_calibration(
    queue: WorkerQueue, tmp_path: Path
) -> None:
    rig = small_rig(n_cameras=3, scale=0.0625)
    record_capture(tmp_path / "capture", 3, rig)
    summary = queue.process_capture(
        tmp_path / "capture", tmp_path / "out", name="seq-42", task=truth_mesh_task, timeout_s=240
    )
    assert summary.ok, summary.error
    recalibrated = rig.model_copy(
        update={"cameras": [rig.cameras[0].model_copy(update={"t": [0.0, 0.0, 9.0]})]}
    )
    for stage in ("initial", "aligned", "final"):
        doc = json.loads((tmp_path / "out" / f"skeleton_{stage}.json").read_text())
        assert doc["schema_version"] == 2 and doc["sequence_id"] == "seq-42"
        # the identity of the rig the take was recorded on, read back through its rig.yaml
        assert doc["calibration"] == calibration_identity(rig).model_dump()
        assert doc["calibration"]["n_cameras"] == 3
        assert doc["calibration"]["sha256"] != calibration_identity(recalibrated).sha256


def _opencv_threads() -> int:
    import cv2

    return int(cv2.getNumThreads())


def test_every_embedded_worker_runs_opencv_on_one_thread(queue: WorkerQueue) -> None:
    # a worker runs one frame per core: OpenCV's own pool on top cost 10 % more CPU
    threads = queue.client.run(_opencv_threads)
    assert len(threads) == 2 and set(threads.values()) == {1}


def _chores_of_this_worker(dask_worker: Any) -> tuple[int, float, float]:
    """(stack samples the profiler took, the event loop's tick interval in s, the memory
    monitor's in s) on this worker, after its tasks ran."""
    history = sum(p["count"] for _, p in dask_worker.profile_history)
    samples = int(dask_worker.profile_recent["count"] + history)
    monitor = dask_worker.periodic_callbacks["memory_monitor"].callback_time / 1000
    return samples, float(dask_worker._tick_interval), float(monitor)


def _busy(seconds: float) -> float:
    import time

    start = time.thread_time()
    while time.thread_time() - start < seconds:
        sum(range(1000))
    return seconds


def test_embedded_workers_run_no_profiler_and_a_slow_tick(queue: WorkerQueue) -> None:
    # Dask's profiler (every 10 ms), 20 ms ticks, 100 ms work stealing and memory checks
    # took 4 % of two cores from the frames (docs/performance.md)
    busy = [
        queue.client.submit(_busy, 0.3, pure=False, workers=[w])
        for w in queue.client.run(_opencv_threads)
    ]
    assert [f.result() for f in busy] == [0.3, 0.3]
    chores = queue.client.run(_chores_of_this_worker)
    assert len(chores) == 2 and set(chores.values()) == {(0, 1.0, 0.5)}
    assert not queue.client.run_on_scheduler(
        lambda dask_scheduler: "stealing" in dask_scheduler.extensions
    )


def _page_faults_of_a_fresh_block(megabytes: int = 64) -> int:
    """Minor page faults while a fresh block from malloc (a zeroed bytearray) is made."""
    import resource

    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    block = bytearray(megabytes * 2**20)
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before
    del block
    return faults


def _transparent_huge_pages() -> bool:
    try:
        mode = Path("/sys/kernel/mm/transparent_hugepage/enabled").read_text()
    except OSError:
        return False
    return "[never]" not in mode


@pytest.mark.skipif(not _transparent_huge_pages(), reason="no transparent huge pages here")
def test_every_embedded_worker_gets_huge_pages_from_malloc(queue: WorkerQueue) -> None:
    # glibc.malloc.hugetlb=1: OpenCV's and open3d's buffers fault 2 MB at a time (a
    # full-resolution frame: ~100 faults instead of ~40 000, 2.5-4 % less CPU)
    faults = queue.client.run(_page_faults_of_a_fresh_block)
    pages = 64 * 2**20 // 4096
    assert len(faults) == 2 and all(f < pages / 8 for f in faults.values()), faults


def _page_faults_of_temporaries(count: int = 50, megabytes: int = 4) -> int:
    """Minor page faults while ``count`` arrays of ``megabytes`` are made, filled and freed."""
    import resource

    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(count):
        np.ones(megabytes * 2**20 // 8)
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before


def test_every_embedded_worker_reuses_the_memory_of_its_temporaries(queue: WorkerQueue) -> None:
    # with Dask's fixed malloc trim threshold every 4 MB temporary was mapped anew: 1024
    # faults each (50 x 1024 here); glibc's own thresholds reuse the freed block
    faults = queue.client.run(_page_faults_of_temporaries)
    pages = 4 * 2**20 // 4096
    assert len(faults) == 2 and all(f < 5 * pages for f in faults.values()), faults


def _cores_of_every_thread() -> set[frozenset[int]]:
    """The distinct affinities of this process's threads."""
    import os

    return {frozenset(os.sched_getaffinity(int(t))) for t in os.listdir("/proc/self/task")}


def _pinned_cores(client: Any) -> list[int]:
    """The core of each worker, ascending (every thread of a worker pinned to one core)."""
    cores = client.run(_cores_of_every_thread).values()
    assert all(len(c) == 1 and len(next(iter(c))) == 1 for c in cores), cores
    return sorted(next(iter(next(iter(c)))) for c in cores)


def _usable_cores() -> int:
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 0


@pytest.mark.skipif(_usable_cores() < 2, reason="one usable core: two workers are not pinned")
def test_every_embedded_worker_has_a_core_of_its_own(queue: WorkerQueue) -> None:
    # floating, a frame's thread woke up on the other worker's core after each short sleep:
    # two Poisson solves side by side took 5.0-5.1 s each floating, 4.3-4.4 s pinned
    # every thread of a worker on one and the same core, and the two workers on two cores
    cores = _pinned_cores(queue.client)
    assert len(cores) == 2 and len(set(cores)) == 2, cores


@pytest.mark.skipif(_usable_cores() < 2, reason="one usable core: two workers are not pinned")
def test_a_restarted_worker_gets_its_core_back_and_unpinned_workers_float() -> None:
    with WorkerQueue(ClusterConfig(workers=2)) as q:
        before = _pinned_cores(q.client)
        q.client.restart(wait_for_workers=True)
        after = _pinned_cores(q.client)
    assert before == after and len(set(before)) == 2, (before, after)
    with WorkerQueue(ClusterConfig(workers=2, pin_workers=False)) as q:
        floating = q.client.run(_cores_of_every_thread)
    import os

    everywhere = {frozenset(os.sched_getaffinity(0))}
    assert all(c == everywhere for c in floating.values()), floating
