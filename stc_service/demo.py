"""The main job on a rig, through the service: what an operator does, end to end.

Start the service, ``POST /capture`` an action, follow the capture and the processing,
fetch the final skeleton, write it with a plot and (on the simulated rig) its error
against the ground truth, print the status page address, and keep serving until Ctrl-C.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import httpx

from stc_service.settings import Settings

TERMINAL = {"done", "failed", "interrupted", "deleted"}
POLL_S = 0.25
"""How often the demo asks for the sequence (the end of the take is timed to this)."""


@dataclass(frozen=True)
class DemoRequest:
    action: str = "arm-stretch"
    seconds: float = 2.0
    fps: float = 15.0
    out_dir: Path = Path("out/demo")
    timeout_s: float = 3600.0


@dataclass(frozen=True)
class DemoResult:
    sequence_id: str
    status: str
    frames: int
    skeleton_path: Path | None
    plot_path: Path | None
    elapsed_s: float
    """From ``POST /capture`` to the final skeleton."""
    take_s: float
    """From ``POST /capture`` to the end of the take (the sequence no longer capturing)."""
    message: str

    @property
    def after_take_s(self) -> float:
        """From the end of the take to the final skeleton."""
        return self.elapsed_s - self.take_s


class DemoError(RuntimeError):
    """The service did not produce a skeleton; the message says why."""


class ServiceThread:
    """uvicorn serving ``create_app(settings)`` in a background thread."""

    def __init__(self, settings: Settings) -> None:
        import uvicorn

        from stc_service.api.app import create_app

        config = uvicorn.Config(
            create_app(settings),
            host=settings.host,
            port=settings.port,
            log_level="warning",
            timeout_graceful_shutdown=3,
        )
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, name="stc-service", daemon=True)
        self.url = f"http://{settings.host}:{settings.port}"

    def start(self, timeout_s: float = 120.0) -> None:
        self.thread.start()
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if not self.thread.is_alive():
                raise DemoError(f"the service did not start on {self.url} (port in use?)")
            try:
                if httpx.get(f"{self.url}/healthz", timeout=2).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.2)
        raise DemoError(f"the service did not answer on {self.url} within {timeout_s:.0f} s")

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=15)


def run_demo(
    base_url: str,
    request: DemoRequest,
    token: str | None,
    on_progress: Callable[[str, int, int], None] | None = None,
) -> DemoResult:
    """Record ``request.action`` through the API and wait for its final skeleton."""
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    start = time.monotonic()
    with httpx.Client(base_url=base_url, headers=headers, timeout=30) as client:
        body = {"action": request.action, "seconds": request.seconds, "fps": request.fps}
        reply = client.post("/capture", json=body)
        if reply.status_code != 202:
            raise DemoError(f"POST /capture answered {reply.status_code}: {reply.text}")
        sequence_id = reply.json()["sequence_id"]
        detail: dict = {}
        take_s = math.nan
        while time.monotonic() - start < request.timeout_s:
            detail = client.get(f"/sequences/{sequence_id}").json()
            if detail["status"] != "capturing" and math.isnan(take_s):
                take_s = time.monotonic() - start
            if on_progress is not None:
                on_progress("capture", detail["frames_captured"], detail["frames_planned"])
                for stage, p in detail.get("progress", {}).items():
                    on_progress(f"process {stage}", int(p["done"]), int(p["total"]))
            if detail["status"] in TERMINAL:
                break
            time.sleep(POLL_S)
        else:
            raise DemoError(f"sequence {sequence_id} not finished after {request.timeout_s:.0f} s")
        if detail["status"] != "done":
            raise DemoError(
                f"sequence {sequence_id} ended {detail['status']}: {detail.get('message', '')}"
            )
        request.out_dir.mkdir(parents=True, exist_ok=True)
        skeleton = client.get(f"/sequences/{sequence_id}/skeleton", params={"stage": "final"})
        if skeleton.status_code != 200:
            raise DemoError(f"GET skeleton answered {skeleton.status_code}: {skeleton.text}")
        skeleton_path = request.out_dir / "skeleton.json"
        skeleton_path.write_bytes(skeleton.content)
        truth = client.get(f"/sequences/{sequence_id}/skeleton", params={"stage": "truth"})
        if truth.status_code == 200:
            (request.out_dir / "ground_truth.json").write_bytes(truth.content)

    from stc_service.export.plot import plot_sequence
    from stc_service.export.skeleton_json import read_skeleton

    plot_path = plot_sequence(
        read_skeleton(skeleton_path),
        request.out_dir / "skeleton.png",
        reference=read_skeleton(request.out_dir / "ground_truth.json")
        if truth.status_code == 200
        else None,
    )
    return DemoResult(
        sequence_id=sequence_id,
        status=detail["status"],
        frames=int(detail["frames_captured"]),
        skeleton_path=skeleton_path,
        plot_path=plot_path,
        elapsed_s=time.monotonic() - start,
        take_s=take_s,
        message=detail.get("message", ""),
    )
