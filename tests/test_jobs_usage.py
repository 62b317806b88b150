"""What each stage of a frame costs its thread: CPU seconds and page faults beside the wall
clock (``reconstruction/usage.py``), recorded in every frame outcome."""

from __future__ import annotations

import mmap
import time
from pathlib import Path

from stc_service.jobs.outputs import JobOutputs
from stc_service.jobs.params import PipelineParams
from stc_service.jobs.tasks import mesh_task
from stc_service.reconstruction.usage import StageUsage
from tests.test_jobs_helpers import body_sequence, write_mesh_folder

PAGE = mmap.PAGESIZE


def _spin(cpu_seconds: float) -> None:
    start = time.thread_time()
    while time.thread_time() - start < cpu_seconds:
        sum(range(1000))


def test_cpu_seconds_count_work_not_waiting_and_faults_count_fresh_pages() -> None:
    usage = StageUsage()
    with usage.stage("waiting"):
        time.sleep(0.2)
    with usage.stage("working"):
        _spin(0.2)
    pages = 2048
    with usage.stage("touching"):
        fresh = mmap.mmap(-1, pages * PAGE)  # anonymous: every page new to the process
        for offset in range(0, pages * PAGE, PAGE):
            fresh[offset] = 1
        fresh.close()
    assert usage.wall_s["waiting"] >= 0.2 and usage.cpu_s["waiting"] < 0.05
    assert usage.cpu_s["working"] >= 0.2 and usage.wall_s["working"] >= usage.cpu_s["working"]
    assert pages <= usage.minor_faults["touching"] < 1.5 * pages
    assert usage.minor_faults["working"] < pages / 8


def test_a_frame_outcome_keeps_the_cpu_and_faults_of_each_stage(tmp_path: Path) -> None:
    meshes, _ = body_sequence(1)
    (path,) = write_mesh_folder(tmp_path / "in", meshes, "m", "z", 0)
    outcome = mesh_task(str(path), 0, str(tmp_path / "out"), PipelineParams())
    assert outcome.ok, outcome.error

    assert set(outcome.cpu_s) == set(outcome.timings) == set(outcome.minor_faults)
    assert {"read", "skeleton", "total"} <= set(outcome.cpu_s)
    for stage, seconds in outcome.cpu_s.items():
        # one thread: its CPU time cannot run ahead of the wall clock
        assert 0 <= seconds <= outcome.timings[stage] * 1.02 + 0.005, stage
    assert outcome.cpu_s["skeleton"] > 0
    assert outcome.cpu_s["total"] >= outcome.cpu_s["read"] + outcome.cpu_s["skeleton"]
    assert JobOutputs(tmp_path / "out").read_outcome(0) == outcome
