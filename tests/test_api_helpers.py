"""Helpers for the API tests (no tests here): a small sim rig, settings, a live server."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TypeVar

import uvicorn
from fastapi import FastAPI

from drivers.config import dump_rig
from stc_service.api.app import create_app
from stc_service.api.state import ServiceState
from stc_service.jobs.protocol import PendingProcessor, Processor
from stc_service.settings import Settings
from tests.rigs import small_sim_rig

TOKEN = "test-token-5b1d"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
UPLOAD = {**AUTH, "Content-Type": "application/octet-stream"}
"""Headers of an archive upload (POST /sequences takes a binary content type only)."""
T = TypeVar("T")


def write_small_rig(
    folder: Path, n_cameras: int = 4, scale: float = 0.0625, fps: float = 15.0
) -> Path:
    """A few sim cameras of the 50-camera rig at a tiny resolution (128x68 at 0.0625)."""
    path = folder / "rig-small.yaml"
    dump_rig(small_sim_rig(n_cameras=n_cameras, scale=scale, fps=fps), path)
    return path


def make_settings(tmp_path: Path, **overrides: object) -> Settings:
    values: dict[str, object] = {
        "data_dir": tmp_path / "data",
        "render_scale": 1.0,
        "api_token": TOKEN,
        "live_preview": False,  # a worker process per app; the preview's tests turn it on
    }
    values.update(overrides)
    if "rig" not in values:
        values["rig"] = write_small_rig(tmp_path)
    return Settings(**values)  # type: ignore[arg-type]


def make_app(tmp_path: Path, processor: Processor | None = None, **overrides: object) -> FastAPI:
    """The service on the small rig. Processing is the real "pending" state by default (no
    worker queue), so tests of capture and storage do not start a Dask cluster; pass a
    processor (``stc_service.jobs.processor.create_processor``) to process for real."""
    settings = make_settings(tmp_path, **overrides)
    return create_app(settings, processor=processor or PendingProcessor())


def service(app: FastAPI) -> ServiceState:
    state: ServiceState = app.state.service
    return state


def wait_for(predicate: Callable[[], T], timeout_s: float = 30.0, every_s: float = 0.05) -> T:
    """Poll until ``predicate()`` is truthy; its value, or AssertionError on timeout."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"condition not met within {timeout_s} s")
        time.sleep(every_s)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextmanager
def live_server(app: FastAPI, log_level: str = "warning") -> Iterator[str]:
    """Serve ``app`` with uvicorn on 127.0.0.1 in a thread; yields the base URL."""
    config = uvicorn.Config(
        app,
        host="127.0.0.1",
        port=free_port(),
        log_level=log_level,
        timeout_graceful_shutdown=1,
        ws="none",
    )
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, name="uvicorn-test", daemon=True)
    thread.start()
    try:
        wait_for(lambda: server.started or not thread.is_alive(), 30)
        if not server.started:
            raise RuntimeError("the test server did not start")
        yield f"http://127.0.0.1:{config.port}"
    finally:
        server.should_exit = True
        thread.join(15)
