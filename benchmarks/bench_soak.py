"""Soak: a long capture on 50 emulated Basler cameras through the running service, while a
client polls the API and 50 clients listen on /events.

    nice .venv/bin/python benchmarks/bench_soak.py --minutes 10 [--width 256] [--fps 15]

The service runs in its own process (``stc serve``'s app on the pylon emulator rig, reduced
resolution, software trigger; no worker queue, so processing does not compete with the
capture). Printed: the frame-set rate held against the trigger rate (whole take, first and
last minute), dropped and missing views, the server's memory in the first and the last
minute (and their ratio), the events each listener got, the polling latency, whether
every frame set is complete on disk, the server's CPU per frame set, the trigger skew
(timestamp spread) and the machine's load average during the take. The emulator renders
its test pattern on the host, and the 50 listeners run in this process, so on a small
machine their CPU competes with the service's.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import psutil

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

N_CAMERAS = 50
POLL_TIMEOUT_S = 30.0


def write_pylon_rig(path: Path, width: int, fps: float) -> None:
    from drivers.config import dump_rig, load_rig
    from drivers.pylon.emulator import emulator_serial

    base = load_rig(REPO / "rig_config" / "sim-50.yaml", render_scale=width / 2048)
    cameras = tuple(
        c.model_copy(update={"backend": "pylon", "serial": emulator_serial(i)})
        for i, c in enumerate(base.cameras[:N_CAMERAS])
    )
    trigger = base.trigger.model_copy(update={"source": "software", "fps": fps})
    rig = base.model_copy(
        update={"cameras": cameras, "trigger": trigger, "name": f"pylon-emu-soak-{width}"}
    )
    dump_rig(rig, path)


def serve(data_dir: Path, rig: Path, port: int) -> None:
    """The service process (run with --serve): no worker queue, no token, loopback."""
    import uvicorn

    from drivers.pylon.emulator import present_emulated_cameras
    from stc_service.api.app import create_app
    from stc_service.jobs.protocol import PendingProcessor
    from stc_service.settings import Settings

    present_emulated_cameras(N_CAMERAS)
    settings = Settings(data_dir=data_dir, rig=rig, render_scale=1.0, port=port)
    uvicorn.run(
        create_app(settings, processor=PendingProcessor()),
        host="127.0.0.1",
        port=port,
        log_level="warning",
    )


@dataclass
class Listener:
    events: int = 0
    capture_events: int = 0
    errors: list[str] = field(default_factory=list)
    triggered: list[tuple[float, int]] = field(default_factory=list)
    """(monotonic s, frame sets triggered): the ``done`` of each capture progress event."""


def listen(url: str, listener: Listener, stop: threading.Event) -> None:
    kind = ""
    try:
        with (
            httpx.Client(timeout=httpx.Timeout(10.0, read=30.0)) as client,
            client.stream("GET", f"{url}/events") as response,
        ):
            for line in response.iter_lines():
                if line.startswith("event:"):
                    listener.events += 1
                    kind = line.partition(":")[2].strip()
                    listener.capture_events += kind == "capture"
                elif kind == "capture" and line.startswith("data:"):
                    data = json.loads(line.partition(":")[2])
                    if data.get("phase") == "capturing":
                        listener.triggered.append((time.monotonic(), int(data["done"])))
                if stop.is_set():
                    return
    except httpx.HTTPError as exc:
        if not stop.is_set():
            listener.errors.append(f"{type(exc).__name__}: {exc}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--fps", type=float, default=15.0)
    parser.add_argument("--width", type=int, default=256, help="image width (of 2048)")
    parser.add_argument("--listeners", type=int, default=50)
    parser.add_argument("--poll-s", type=float, default=0.5)
    parser.add_argument("--serve", nargs=3, metavar=("DATA", "RIG", "PORT"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.serve:
        serve(Path(args.serve[0]), Path(args.serve[1]), int(args.serve[2]))
        return

    from drivers.recording import complete_frames
    from tests.test_api_helpers import free_port

    n_frames = max(1, round(args.minutes * 60 * args.fps))
    with tempfile.TemporaryDirectory(prefix="stc-soak-", ignore_cleanup_errors=True) as tmp:
        rig_path, data_dir, port = Path(tmp) / "rig.yaml", Path(tmp) / "data", free_port()
        write_pylon_rig(rig_path, args.width, args.fps)
        server = subprocess.Popen(
            [sys.executable, __file__, "--serve", str(data_dir), str(rig_path), str(port)],
            env={**os.environ, "PYTHONPATH": str(REPO)},
        )
        url = f"http://127.0.0.1:{port}"
        try:
            run(args, url, server, n_frames, data_dir, complete_frames)
        finally:
            server.terminate()
            try:
                server.wait(60)
            except subprocess.TimeoutExpired:
                server.kill()
                server.wait(30)


def run(args, url, server, n_frames, data_dir, complete_frames) -> None:  # type: ignore[no-untyped-def]
    client = httpx.Client(base_url=url, timeout=POLL_TIMEOUT_S)
    deadline = time.monotonic() + 120
    while True:
        try:
            if client.get("/healthz").json()["rig_open"]:
                break
        except httpx.HTTPError:
            pass
        if time.monotonic() > deadline or server.poll() is not None:
            raise SystemExit("the service did not start")
        time.sleep(0.5)
    rig = client.get("/rig").json()
    width, height = rig["cameras"][0]["width"], rig["cameras"][0]["height"]
    stop = threading.Event()
    listeners = [Listener() for _ in range(args.listeners)]
    threads = [
        threading.Thread(target=listen, args=(url, lst, stop), daemon=True) for lst in listeners
    ]
    for t in threads:
        t.start()
    time.sleep(2)
    process = psutil.Process(server.pid)

    def server_cpu_s() -> float:
        procs = [process, *process.children(recursive=True)]
        return sum(sum(p.cpu_times()[:2]) for p in procs)

    cpu0, client_cpu0 = server_cpu_s(), time.process_time()
    started = client.post("/capture", json={"frames": n_frames, "fps": args.fps})
    if started.status_code != 202:
        raise SystemExit(f"POST /capture: {started.status_code} {started.text}")
    sid = started.json()["sequence_id"]
    t0 = time.monotonic()
    samples: list[tuple[float, int, int]] = []  # (s since start, frames captured, server RSS)
    loads: list[float] = []  # the machine's 1-minute load average at each sample
    latencies: list[float] = []
    status = "capturing"
    poll_failures = 0
    detail = {"frames_captured": 0}
    while status == "capturing":
        for path in (f"/sequences/{sid}", "/rig", "/healthz", "/sequences?limit=5"):
            q0 = time.perf_counter()
            try:
                reply = client.get(path)
            except httpx.TimeoutException:
                poll_failures += 1  # counted: an answer slower than the client's timeout
                continue
            latencies.append(time.perf_counter() - q0)
            if reply.status_code != 200:
                poll_failures += 1
            elif path.startswith("/sequences/"):
                detail = reply.json()
                status = detail["status"]
        rss = process.memory_info().rss + sum(
            c.memory_info().rss for c in process.children(recursive=True)
        )
        samples.append((time.monotonic() - t0, detail["frames_captured"], rss))
        loads.append(os.getloadavg()[0])
        time.sleep(args.poll_s)
    stop.set()
    cpu_s, client_cpu_s = server_cpu_s() - cpu0, time.process_time() - client_cpu0
    detail = client.get(f"/sequences/{sid}").json()
    cameras = client.get("/rig").json()["cameras"]
    elapsed = detail["timings"].get("capture", samples[-1][0])
    capture_dir = data_dir / "sequences" / sid / "capture"
    on_disk = complete_frames(capture_dir)
    full_sets = sum(
        1
        for k in on_disk
        if len(list((capture_dir / "frames" / f"{k:06d}").iterdir())) == N_CAMERAS
    )
    meta = json.loads((capture_dir / "capture.json").read_text())
    spreads = sorted(f["spread_ns"] / 1e6 for f in meta["frames"])

    window = min(60.0, elapsed / 3)

    def rate(lo: float, hi: float) -> float:
        inside = [(t, n) for t, n, _ in samples if lo <= t <= hi]
        if len(inside) < 2 or inside[-1][0] == inside[0][0]:
            return float("nan")
        return (inside[-1][1] - inside[0][1]) / (inside[-1][0] - inside[0][0])

    def rss_mean(lo: float, hi: float) -> float:
        return statistics.mean(r for t, _, r in samples if lo <= t <= hi) / 2**20

    end = samples[-1][0]
    first_rss, last_rss = rss_mean(0, window), rss_mean(end - window, end)
    dropped = sum(c["frames_dropped"] for c in cameras)
    missing = sum(len(m["cameras"]) for m in detail["missing_views"])
    events = [lst.capture_events for lst in listeners]
    triggered = [(t - t0, n) for t, n in listeners[0].triggered]

    def trigger_rate(lo: float, hi: float) -> float:
        inside = [(t, n) for t, n in triggered if lo <= t <= hi]
        if len(inside) < 2 or inside[-1][0] == inside[0][0]:
            return float("nan")
        return (inside[-1][1] - inside[0][1]) / (inside[-1][0] - inside[0][0])

    def backlog(t: float) -> int:
        """Frame sets triggered but not yet in the store (written or queued) at ``t``."""
        done = max((n for s, n in triggered if s <= t), default=0)
        return done - max((n for s, n, _ in samples if s <= t), default=0)

    trigger_end = triggered[-1][0] if triggered else 0.0
    lat = sorted(latencies)
    print(
        f"soak: {args.minutes:g} min, {N_CAMERAS} emulated pylon cameras at {width}x{height}, "
        f"software trigger {args.fps:g} fps, {args.listeners} /events listeners, "
        f"polling every {args.poll_s:g} s"
    )
    print(
        f"  status {detail['status']}: {detail['frames_captured']}/{n_frames} frame sets in "
        f"{elapsed:.1f} s = {detail['frames_captured'] / elapsed:.2f} frame sets/s "
        f"(ratio to the trigger rate {detail['frames_captured'] / elapsed / args.fps:.3f})"
    )
    print(
        f"  stored: rate in the first {window:.0f} s {rate(0, window):.2f}/s, in the last "
        f"{window:.0f} s {rate(end - window, end):.2f}/s"
    )
    print(
        f"  trigger loop: {triggered[-1][1] if triggered else 0} frame sets triggered in "
        f"{trigger_end:.1f} s, rate in the first {window:.0f} s "
        f"{trigger_rate(0, window):.2f}/s, in the last {window:.0f} s "
        f"{trigger_rate(trigger_end - window, trigger_end):.2f}/s; frame sets waiting for "
        f"the writer (or the store's 0.5 s batch) at most "
        f"{max((backlog(t) for t, _, _ in samples), default=0)}"
    )
    print(
        f"  dropped frames (cameras) {dropped}, missing views {missing}, flagged frame sets "
        f"{len(meta.get('flagged_frames', []))}"
    )
    print(
        f"  server memory (RSS, with children) first {window:.0f} s {first_rss:.0f} MiB, "
        f"last {window:.0f} s {last_rss:.0f} MiB, ratio {last_rss / first_rss:.3f}"
    )
    print(
        f"  /events: {min(events)}..{max(events)} capture events per listener (of "
        f"{detail['frames_captured'] + 2}: started, one per frame set, the end), "
        f"{sum(len(lst.errors) for lst in listeners)} listener errors"
    )
    print(
        f"  polling latency p50 {1e3 * lat[len(lat) // 2]:.1f} ms, "
        f"p95 {1e3 * lat[int(len(lat) * 0.95)]:.1f} ms, max {1e3 * lat[-1]:.0f} ms over "
        f"{len(lat)} requests; {poll_failures} failed or slower than {POLL_TIMEOUT_S:.0f} s"
    )
    print(
        f"  server CPU {1e3 * cpu_s / max(1, detail['frames_captured']):.1f} ms per frame set "
        f"({100 * cpu_s / elapsed:.0f} % of one core over the take); this client's "
        f"{args.listeners} listeners and poller {100 * client_cpu_s / elapsed:.0f} %"
    )
    if spreads:
        print(
            f"  trigger skew (timestamp spread in a frame set) median "
            f"{spreads[len(spreads) // 2]:.2f} ms, p95 {spreads[int(len(spreads) * 0.95)]:.2f} "
            f"ms, max {spreads[-1]:.2f} ms"
        )
    print(
        f"  machine load average (1 min) during the take: mean {statistics.mean(loads):.1f}, "
        f"max {max(loads):.1f} on {os.cpu_count()} cores"
    )
    print(
        f"  on disk: {len(on_disk)} complete frame sets, {full_sets} with all {N_CAMERAS} "
        f"views; every frame set on disk: {on_disk == list(range(n_frames))}"
    )


if __name__ == "__main__":
    main()
