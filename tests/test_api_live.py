"""The API over a real socket (uvicorn on 127.0.0.1): server-sent events, logs."""

from __future__ import annotations

import json
import logging
import threading
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from drivers.registry import RigOptions
from drivers.sim.faults import FaultConfig
from drivers.sim.scene import SimOptions
from stc_service.api.app import create_app
from stc_service.jobs.protocol import PendingProcessor
from tests.rigs import small_sim_rig
from tests.test_api_helpers import AUTH, TOKEN, live_server, make_app, make_settings


def _events(response: httpx.Response) -> Iterator[tuple[str, dict[str, object]]]:
    """Parse an SSE stream into (event type, data) pairs."""
    kind, data = "message", ""
    for line in response.iter_lines():
        if line == "":
            if data:
                yield kind, json.loads(data)
            kind, data = "message", ""
        elif line.startswith("event:"):
            kind = line.split(":", 1)[1].strip()
        elif line.startswith("data:"):
            data += line.split(":", 1)[1].strip()


@pytest.fixture
def base_url(tmp_path: Path) -> Iterator[str]:
    with live_server(make_app(tmp_path)) as url:
        yield url


def test_events_stream_capture_progress_live(base_url: str) -> None:
    n_frames = 5
    with (
        httpx.Client(base_url=base_url, timeout=30) as client,
        client.stream("GET", "/events") as stream,
    ):
        assert stream.status_code == 200
        assert stream.headers["content-type"].startswith("text/event-stream")
        events = _events(stream)
        kind, hello = next(events)
        assert kind == "hello" and hello["capturing"] is False
        started = httpx.post(f"{base_url}/capture", json={"frames": n_frames}, headers=AUTH)
        assert started.status_code == 202
        sid = started.json()["sequence_id"]
        progress: list[int] = []
        phases: list[str] = []
        kinds: set[str] = set()
        for kind, data in events:
            kinds.add(kind)
            if kind != "capture" or data.get("id") != sid:
                continue
            phases.append(str(data["phase"]))
            if data["phase"] == "capturing":
                progress.append(int(data["done"]))  # type: ignore[call-overload]
            if data["phase"] not in ("started", "capturing"):
                break
    assert phases[0] == "started" and phases[-1] == "complete"
    assert progress == list(range(1, n_frames + 1))
    final = httpx.get(f"{base_url}/sequences/{sid}").json()
    assert final["status"] == "captured" and final["frames_captured"] == n_frames


def test_a_camera_that_drops_out_is_reported_live_and_recorded(tmp_path: Path) -> None:
    victim = small_sim_rig(n_cameras=4, scale=0.0625).cameras[1].id
    options = RigOptions(
        backend_options={"sim": SimOptions(faults=FaultConfig(disconnect_at={victim: 2}))}
    )
    app = create_app(make_settings(tmp_path), rig_options=options, processor=PendingProcessor())
    with live_server(app) as url, httpx.stream("GET", f"{url}/events", timeout=30) as stream:
        events = _events(stream)
        next(events)
        sid = httpx.post(f"{url}/capture", json={"frames": 5}, headers=AUTH).json()["sequence_id"]
        missing: list[list[str]] = []
        states: dict[str, list[str]] = {}
        for kind, data in events:
            if kind == "capture" and data["phase"] == "capturing":
                missing.append(list(data["missing"]))  # type: ignore[call-overload]
            if kind == "camera":
                states.setdefault(str(data["id"]), []).append(str(data["state"]))
            if len(missing) == 5 and "disconnected" in states.get(victim, []):
                break
        assert missing == [[], [], [victim], [victim], [victim]]
        # only the victim was reported disconnected
        assert all("disconnected" not in v for cam, v in states.items() if cam != victim)
        seq = httpx.get(f"{url}/sequences/{sid}").json()
        assert seq["frames_captured"] == 5
        assert seq["missing_views"] == [{"frame": k, "cameras": [victim]} for k in (2, 3, 4)]
        rig = {c["id"]: c for c in httpx.get(f"{url}/rig").json()["cameras"]}
        assert rig[victim]["state"] == "disconnected" and rig[victim]["last_error"]
        # the rig snapshot event names its fields as GET /rig does
        snapshot = next(data for kind, data in events if kind == "rig")
        cameras = {str(c["id"]): c for c in snapshot["cameras"]}  # type: ignore[attr-defined]
        assert set(cameras) == set(rig)
        assert all(set(c) <= set(rig[cam]) for cam, c in cameras.items())
        assert cameras[victim]["frames_grabbed"] == rig[victim]["frames_grabbed"] >= 2
        assert httpx.get(f"{url}/sequences/{sid}/frames/3/images/{victim}").status_code == 404
        assert httpx.get(f"{url}/sequences/{sid}/frames/1/images/{victim}").status_code == 200


def test_every_client_gets_the_events(base_url: str) -> None:
    n_clients = 8
    received: dict[int, list[int]] = {i: [] for i in range(n_clients)}
    ready = threading.Barrier(n_clients + 1, timeout=30)

    def listen(i: int) -> None:
        with httpx.stream("GET", f"{base_url}/events", timeout=30) as stream:
            events = _events(stream)
            next(events)  # hello
            ready.wait()
            for kind, data in events:
                if kind == "capture" and data["phase"] == "capturing":
                    received[i].append(int(data["done"]))  # type: ignore[call-overload]
                if kind == "capture" and data["phase"] == "complete":
                    return

    threads = [threading.Thread(target=listen, args=(i,), daemon=True) for i in range(n_clients)]
    for t in threads:
        t.start()
    ready.wait()
    assert httpx.get(f"{base_url}/healthz").json()["event_clients"] == n_clients
    assert httpx.post(f"{base_url}/capture", json={"frames": 3}, headers=AUTH).status_code == 202
    for t in threads:
        t.join(30)
    assert all(received[i] == [1, 2, 3] for i in range(n_clients)), received


def test_the_token_never_reaches_the_logs(tmp_path: Path) -> None:
    records: list[str] = []

    class Collect(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            records.append(self.format(record) + repr(record.args))

    handler = Collect(level=logging.DEBUG)
    names = ("", "uvicorn", "uvicorn.access", "uvicorn.error", "stc_service")
    root = logging.getLogger()
    root.addHandler(handler)
    root_level = root.level
    root.setLevel(logging.DEBUG)
    try:
        app = make_app(tmp_path)
        with live_server(app, log_level="debug") as url:
            # uvicorn configured its loggers at start-up; listen to them from now on
            for name in names[1:]:
                logging.getLogger(name).addHandler(handler)
            wrong = httpx.post(
                f"{url}/capture",
                json={"frames": 1},
                headers={"Authorization": f"Bearer {TOKEN}-wrong"},
            )
            assert wrong.status_code == 403
            ok = httpx.post(f"{url}/capture", json={"frames": 1}, headers=AUTH)
            assert ok.status_code == 202
            httpx.get(f"{url}/sequences", headers=AUTH, cookies={"stc_token": TOKEN})
    finally:
        for name in names:
            logging.getLogger(name).removeHandler(handler)
        root.setLevel(root_level)
    text = "\n".join(records)
    assert '"GET /sequences HTTP/1.1" 200' in text  # the access log was captured
    assert TOKEN not in text
