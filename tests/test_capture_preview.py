"""The live skeleton preview during a take on the simulated rig: preview skeletons arrive
over ``GET /events`` and ``GET /rig/preview``, each close to the simulator's true joints of
its frame, and the take itself records the same frame sets as without the preview."""

from __future__ import annotations

import contextlib
import json
import threading
from multiprocessing.shared_memory import SharedMemory
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from stc_service.api.app import create_app
from stc_service.jobs.protocol import PendingProcessor
from tests.test_api_helpers import (
    AUTH,
    live_server,
    make_settings,
    service,
    wait_for,
    write_small_rig,
)
from tests.test_api_live import _events

N_CAMERAS = 25  # every other camera of sim-50: the preview's hull needs many views
SCALE = 0.125  # 256x136, the preview's own width: no shrinking
MAX_FRAMES = 600  # the take runs until two frame sets were previewed, then is stopped
FPS = 3.0
PREVIEW_WAIT_S = 180.0  # a loaded test host previews slowly: wait for it, never time it
MAX_MPJPE_M = 0.05
MIN_JOINTS_FOUND = 14  # arms held at the sides fuse with the trunk at 1/8 scale
PREVIEW_NICE = 10  # the shared test host runs other jobs at nice 10: 19 would starve it


def _capture(
    url: str, app: Any, frames: int, until_previews: int = 0
) -> tuple[str, list[dict[str, Any]]]:
    """Record ``frames`` at FPS, or, with ``until_previews``, until that many frame sets were
    previewed (then the operator stops the take); returns the sequence id and the preview
    events seen (the stream is read until the server stops, after the last preview is in)."""
    previews: list[dict[str, Any]] = []
    opened = threading.Event()

    def collect() -> None:
        with httpx.Client(base_url=url, timeout=60) as client, client.stream("GET", "/events") as s:
            opened.set()
            with contextlib.suppress(httpx.HTTPError):  # the server stops mid-stream
                previews.extend(data for kind, data in _events(s) if kind == "preview")

    reader = threading.Thread(target=collect, daemon=True)
    reader.start()
    opened.wait(10)
    started = httpx.post(f"{url}/capture", json={"frames": frames, "fps": FPS}, headers=AUTH)
    assert started.status_code == 202, started.text
    sid = str(started.json()["sequence_id"])
    captures = service(app).captures
    if until_previews:
        wait_for(lambda: len({p["index"] for p in previews}) >= until_previews, PREVIEW_WAIT_S)
        assert httpx.post(f"{url}/capture/stop", headers=AUTH).status_code == 200
    wait_for(lambda: not captures.capturing, 60)
    if captures.live_preview is not None:
        wait_for(lambda: not captures.live_preview.busy, 60)
    return sid, previews


def _recorded(app: Any, sid: str) -> tuple[int, dict[str, int], dict[int, np.ndarray]]:
    store = service(app).store
    capture_dir = store.files.capture_dir(sid)
    meta = json.loads((capture_dir / "capture.json").read_text())
    truth = json.loads((capture_dir / "ground_truth.json").read_text())
    joints = {int(f["index"]): np.asarray(f["joints"], dtype=float) for f in truth["frames"]}
    return int(meta["frame_count"]), dict(meta["missing_views"]), joints


def test_preview_skeletons_follow_the_truth_and_leave_the_take_alone(tmp_path: Path) -> None:
    rig = write_small_rig(tmp_path, n_cameras=N_CAMERAS, scale=SCALE, fps=FPS)
    app = create_app(
        make_settings(tmp_path / "on", rig=rig, live_preview=True, preview_nice=PREVIEW_NICE),
        processor=PendingProcessor(),
    )
    with live_server(app) as url:
        preview = service(app).captures.live_preview
        assert preview is not None
        wait_for(lambda: preview.ready, 60)  # the worker process is up before the take
        missing = httpx.get(f"{url}/rig/preview")
        assert missing.status_code == 404 and "no take" in missing.json()["detail"]
        sid, previews = _capture(url, app, MAX_FRAMES, until_previews=2)
        frames_on, missing_on, truth = _recorded(app, sid)
        latest = httpx.get(f"{url}/rig/preview")
        blocks = [w.frames.memory.name for w in preview._workers if w.frames is not None]
    assert latest.status_code == 200, latest.text
    assert blocks  # the frame sets went through shared memory ...
    for name in blocks:  # ... and the service's shutdown removed it
        with pytest.raises(FileNotFoundError):
            SharedMemory(name=name)
    indices = [p["index"] for p in previews]
    timing = [(p["index"], p["compute_s"], p["age_s"]) for p in previews]
    assert len(set(indices)) >= 2, timing  # more than one frame set previewed, live
    assert indices == sorted(indices)  # newest first: never an older set after a newer one
    for p in previews:
        joints = np.array([j if j is not None else [np.nan] * 3 for j in p["joints"]])
        found = np.isfinite(joints).all(axis=1)
        assert found.sum() >= MIN_JOINTS_FOUND, (p["index"], int(found.sum()))
        error = np.linalg.norm(joints[found] - truth[p["index"]][found], axis=1)
        assert error.mean() <= MAX_MPJPE_M, (p["index"], error.mean())
        assert p["age_s"] >= p["compute_s"] > 0
    body = latest.json()
    assert body["id"] == sid and body["index"] == previews[-1]["index"]
    assert body["capturing"] is False and body["age_s"] >= previews[-1]["age_s"]

    # the same take without the preview records the same frame sets and drops
    app_off = create_app(make_settings(tmp_path / "off", rig=rig), processor=PendingProcessor())
    with live_server(app_off) as url:
        off = httpx.get(f"{url}/rig/preview")
        assert off.status_code == 404 and "off" in off.json()["detail"]
        sid_off, previews_off = _capture(url, app_off, frames_on)
        frames_off, missing_off, _ = _recorded(app_off, sid_off)
    assert previews_off == []
    assert 2 <= frames_on == frames_off < MAX_FRAMES
    assert missing_on == missing_off
