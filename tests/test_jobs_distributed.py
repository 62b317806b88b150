"""A real Dask cluster: ``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1.

A short capture goes through them; one worker is killed (SIGKILL) while it processes a
frame, and every frame still comes back exactly once.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from stc_service.jobs.cluster import ClusterConfig, ClusterUnavailableError
from stc_service.jobs.events import JobEvent
from stc_service.jobs.queue import WorkerQueue
from tests.test_jobs_helpers import (
    FAST,
    marked_frame_task,
    record_capture,
    small_rig,
    started_by,
    wait_until,
)

REPO = Path(__file__).resolve().parent.parent
DASK = Path(sys.executable).with_name("dask")


@dataclass
class DaskProcesses:
    address: str
    scheduler: subprocess.Popen[bytes]
    workers: list[subprocess.Popen[bytes]]


def _stop(process: subprocess.Popen[bytes]) -> None:
    if process.poll() is None:
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


@pytest.fixture
def dask_processes(tmp_path: Path) -> Iterator[DaskProcesses]:
    if not DASK.is_file():
        pytest.skip(f"no dask command beside {sys.executable}")
    scheduler_file = tmp_path / "scheduler.json"
    env = {**os.environ, "PYTHONPATH": str(REPO), "DASK_LOGGING__DISTRIBUTED": "error"}
    log = (tmp_path / "dask.log").open("wb")
    common = {"cwd": tmp_path, "env": env, "stdout": log, "stderr": subprocess.STDOUT}
    scheduler = subprocess.Popen(
        [
            str(DASK),
            "scheduler",
            "--host",
            "127.0.0.1",
            "--port",
            "0",
            "--dashboard-address",
            "127.0.0.1:0",
            "--scheduler-file",
            str(scheduler_file),
        ],
        **common,  # type: ignore[call-overload]
    )
    workers: list[subprocess.Popen[bytes]] = []
    try:
        wait_until(scheduler_file.exists, 60, "the scheduler start")
        address = json.loads(scheduler_file.read_text())["address"]
        for i in range(2):
            workers.append(
                subprocess.Popen(
                    [
                        str(DASK),
                        "worker",
                        address,
                        "--nthreads",
                        "1",
                        "--no-nanny",
                        "--host",
                        "127.0.0.1",
                        "--dashboard-address",
                        "127.0.0.1:0",
                        "--name",
                        f"worker-{i}",
                        "--local-directory",
                        str(tmp_path / f"w{i}"),
                        "--death-timeout",
                        "60",
                    ],
                    **common,  # type: ignore[call-overload]
                )
            )
        yield DaskProcesses(address, scheduler, workers)
    finally:
        for process in [*workers, scheduler]:
            _stop(process)
        log.close()


def test_unreachable_scheduler_is_a_clear_error() -> None:
    with pytest.raises(ClusterUnavailableError, match="cannot reach the Dask scheduler"):
        WorkerQueue(ClusterConfig(scheduler="tcp://127.0.0.1:9", connect_timeout_s=1))


def test_killed_worker_every_frame_exactly_once(
    dask_processes: DaskProcesses, tmp_path: Path
) -> None:
    capture = tmp_path / "capture"
    record_capture(capture, 4, small_rig(n_cameras=8, scale=0.125))
    out = tmp_path / "out"
    killed: dict[str, int] = {}

    with WorkerQueue(ClusterConfig(scheduler=dask_processes.address)) as queue:
        wait_until(lambda: queue.worker_count() == 2, 60, "two workers joining")
        pid_of = {addr: pid for addr, pid in queue.client.run(os.getpid).items()}
        ours = {p.pid for p in dask_processes.workers}
        assert set(pid_of.values()) == ours

        def kill_a_busy_worker(event: JobEvent) -> None:
            if killed or event.kind not in ("frame_done", "frame_error"):
                return
            finished = {int(p.stem) for p in (out / "frames").glob("*.json")}
            for index, pids in started_by(out).items():
                if index not in finished:  # started, not finished: in flight on that pid
                    victim = next(a for a, pid in pid_of.items() if pid == pids[-1])
                    os.kill(pid_of[victim], signal.SIGKILL)
                    killed[victim] = index
                    return

        summary = queue.process_capture(
            capture, out, kill_a_busy_worker, params=FAST, task=marked_frame_task, timeout_s=400
        )
        assert queue.worker_count() == 1

    ((victim, interrupted),) = killed.items()
    assert [p.poll() for p in dask_processes.workers].count(-signal.SIGKILL) == 1
    assert [o.index for o in summary.outcomes] == list(range(4))
    assert all(o.ok for o in summary.outcomes), [(o.index, o.error) for o in summary.outcomes]
    assert all(o.worker != victim for o in summary.outcomes if o.index == interrupted)
    assert len(started_by(out)[interrupted]) == 2, "the interrupted frame was not rerun"
    assert sorted(p.name for p in (out / "frames").iterdir()) == [f"{k:06d}.json" for k in range(4)]
    assert sorted(p.name for p in (out / "meshes").iterdir()) == [f"{k:06d}.ply" for k in range(4)]
    assert summary.ok and summary.sequences["final"].n_frames == 4
