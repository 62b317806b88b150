"""Kill the service (SIGKILL) in the middle of a capture; after a restart the sequence is
``interrupted`` and every complete frame set written before the kill is kept."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import datetime
from pathlib import Path

import cv2
import httpx
import pytest

from drivers.config import load_rig
from drivers.recording import complete_frames
from stc_service.store import SequenceStatus, SequenceStore
from tests.test_api_helpers import AUTH, TOKEN, free_port, wait_for, write_small_rig

REPO = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.slow


@contextmanager
def service_process(tmp_path: Path, rig: Path) -> Iterator[tuple[str, subprocess.Popen[bytes]]]:
    port = free_port()
    env = {
        **os.environ,
        "STC_DATA_DIR": str(tmp_path / "data"),
        "STC_RIG": str(rig),
        "STC_RENDER_SCALE": "1.0",
        "STC_API_TOKEN": TOKEN,
    }
    log = (tmp_path / f"service-{port}.log").open("wb")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "uvicorn",
            "--factory",
            "stc_service.api.app:create_app_from_env",
            "--host",
            "127.0.0.1",
            "--port",
            str(port),
            "--log-level",
            "warning",
        ],
        cwd=tmp_path,
        env=env,
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    url = f"http://127.0.0.1:{port}"

    def up() -> bool:
        if proc.poll() is not None:
            raise AssertionError((tmp_path / f"service-{port}.log").read_text())
        try:
            return httpx.get(f"{url}/healthz", timeout=2).status_code == 200
        except httpx.TransportError:
            return False

    try:
        wait_for(up, 60, 0.2)
        yield url, proc
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                # a graceful stop closes the embedded Dask cluster; on a loaded host that
                # took over 15 s, and the process left running failed the next test
                proc.wait(30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(10)
        log.close()


def test_sigkill_mid_capture_keeps_complete_frame_sets(tmp_path: Path) -> None:
    rig_path = write_small_rig(tmp_path)
    cameras = load_rig(rig_path).camera_ids
    data = tmp_path / "data"
    with service_process(tmp_path, rig_path) as (url, proc):
        started = httpx.post(f"{url}/capture", json={"frames": 600, "fps": 15}, headers=AUTH)
        assert started.status_code == 202
        sid = started.json()["sequence_id"]
        wait_for(lambda: httpx.get(f"{url}/sequences/{sid}").json()["frames_captured"] >= 6, 60)
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    capture_dir = data / "sequences" / sid / "capture"
    on_disk = complete_frames(capture_dir)
    assert len(on_disk) >= 6 and on_disk == list(range(len(on_disk)))

    with service_process(tmp_path, rig_path) as (url, _):
        seq = httpx.get(f"{url}/sequences/{sid}").json()
        assert seq["status"] == "interrupted", seq
        assert seq["frames_captured"] == len(on_disk)
        assert "complete frame sets were kept" in seq["message"]
        # capture.json on disk agrees with the store
        meta = json.loads((capture_dir / "capture.json").read_text())
        assert meta["status"] == "interrupted" and meta["frame_count"] == len(on_disk)
        assert meta["stopped_at"] == len(on_disk)
        assert {f["index"] for f in meta["frames"]} <= set(on_disk)
        assert len(meta["frames"]) >= len(on_disk) - 1
        # every kept frame set is whole: one decodable image per camera
        for k in on_disk:
            names = sorted(p.name for p in (capture_dir / "frames" / f"{k:06d}").iterdir())
            assert names == sorted(f"{c}.png" for c in cameras)
            last = httpx.get(f"{url}/sequences/{sid}/frames/{k}/images/{cameras[-1]}")
            assert last.status_code == 200
        image = cv2.imread(str(capture_dir / "frames" / f"{on_disk[-1]:06d}" / f"{cameras[0]}.png"))
        assert image is not None and image.shape[:2] == (68, 128)
        # the interrupted take is kept as pending processing, and the rig is free again
        pending = httpx.get(f"{url}/sequences/{sid}/skeleton")
        assert pending.status_code == 202 and pending.json()["status"] == "interrupted"
        again = httpx.post(f"{url}/capture", json={"frames": 2}, headers=AUTH)
        assert again.status_code == 202
        new = again.json()["sequence_id"]
        wait_for(lambda: httpx.get(f"{url}/sequences/{new}").json()["status"] != "capturing", 60)


def test_sigkill_mid_processing_resumes_by_itself(tmp_path: Path) -> None:
    """A sequence that was processing when the service died is queued again on start (the
    worker queue reuses frames already finished); without a worker queue in the build it
    goes back to ``captured`` with the reason."""
    rig_path = write_small_rig(tmp_path, n_cameras=8)  # enough views to finish
    data = tmp_path / "data"
    with service_process(tmp_path, rig_path) as (url, proc):
        available = httpx.get(f"{url}/healthz").json()["processing_available"]
        started = httpx.post(f"{url}/capture", json={"frames": 2}, headers=AUTH)
        sid = started.json()["sequence_id"]
        settled = ("processing", "done", "failed") if available else ("captured",)
        wait_for(lambda: httpx.get(f"{url}/sequences/{sid}").json()["status"] in settled, 60)
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    store = SequenceStore.open(f"sqlite:///{data / 'stc.sqlite3'}", data)
    # whatever processing had reached, the service died with the sequence unfinished
    store.set_status(sid, SequenceStatus.PROCESSING, "queued for processing")
    killed_at = store.get(sid).updated_at
    store.close()
    with service_process(tmp_path, rig_path) as (url, _):
        if available:
            seq = wait_for(
                lambda: (
                    (s := httpx.get(f"{url}/sequences/{sid}").json())["status"]
                    in ("done", "failed")
                    and s
                ),
                120,
            )
            # it ran again after the restart, over the kept frames, and reported back
            assert seq["progress"]["frames"] == {"done": 2, "total": 2}, seq
            assert datetime.fromisoformat(seq["updated_at"]) > killed_at
            assert seq["status"] == "done", seq
            skeleton = httpx.get(f"{url}/sequences/{sid}/skeleton")
            assert skeleton.status_code == 200 and len(skeleton.json()["frames"]) == 2
        else:
            seq = httpx.get(f"{url}/sequences/{sid}").json()
            assert seq["status"] == "captured" and "not available" in seq["message"], seq
        assert seq["frames_captured"] == 2
        assert len(complete_frames(data / "sequences" / sid / "capture")) == 2
