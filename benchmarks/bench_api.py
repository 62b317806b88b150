"""API figures: GET /sequences/{id}/skeleton latency for a 1,000-frame sequence (p50, p99)
and how many concurrent /events clients get an update in under 1 s.

Everything runs on this machine over 127.0.0.1 (server and clients share the CPUs), on a
4-camera sim rig; the skeleton is a synthetic 1,000-frame document stored through the
store's API.

    .venv/bin/python benchmarks/bench_api.py [--requests 300] [--clients 10,50,100,200,400]
"""

from __future__ import annotations

import argparse
import asyncio
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from stc_service.skeleton.joints import N_JOINTS  # noqa: E402
from stc_service.store import SequenceKind, SequenceStatus, SkeletonDocument  # noqa: E402
from tests.test_api_helpers import live_server, make_app, service  # noqa: E402


def skeleton_document(n_frames: int, rng: np.random.Generator) -> SkeletonDocument:
    base = rng.normal(0, 0.3, (N_JOINTS, 3)) + [0, 0, 1.0]
    joints = base + np.cumsum(rng.normal(0, 0.003, (n_frames, N_JOINTS, 3)), axis=0)
    frames = [
        {
            "index": k,
            "t": k / 30,
            "joints": joints[k].round(6).tolist(),
            "confidence": [1.0] * N_JOINTS,
        }
        for k in range(n_frames)
    ]
    return SkeletonDocument.model_validate({"fps": 30.0, "stage": "final", "frames": frames})


def percentile(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q))


def bench_skeleton(url: str, sid: str, n_requests: int) -> None:
    with httpx.Client(base_url=url, timeout=30) as client:
        for fmt in ("json", "csv"):
            for _ in range(5):  # warm-up
                client.get(f"/sequences/{sid}/skeleton", params={"format": fmt})
            times = []
            size = 0
            for _ in range(n_requests):
                t0 = time.perf_counter()
                response = client.get(f"/sequences/{sid}/skeleton", params={"format": fmt})
                times.append((time.perf_counter() - t0) * 1000)
                assert response.status_code == 200
                size = len(response.content)
            print(
                f"GET /sequences/{{id}}/skeleton?format={fmt} (1000 frames, {size / 1e6:.2f} MB):"
                f" p50 {percentile(times, 50):.1f} ms, p99 {percentile(times, 99):.1f} ms,"
                f" mean {statistics.mean(times):.1f} ms over {n_requests} requests"
            )


async def _clients_round(url: str, app: object, n_clients: int, n_updates: int) -> list[float]:
    """Open n SSE streams, publish ``n_updates`` events, return every delivery latency (s)."""
    bus = service(app).bus  # type: ignore[arg-type]
    latencies: list[float] = []
    connected = 0
    all_connected = asyncio.Event()
    limits = httpx.Limits(max_connections=None, max_keepalive_connections=None)
    async with httpx.AsyncClient(base_url=url, timeout=60, limits=limits) as client:

        async def listen() -> None:
            nonlocal connected
            async with client.stream("GET", "/events") as stream:
                got = 0
                async for line in stream.aiter_lines():
                    if line.startswith("event: hello"):
                        connected += 1
                        if connected == n_clients:
                            all_connected.set()
                    elif line.startswith("data:") and '"bench_sent"' in line:
                        sent = float(line.split('"bench_sent":')[1].split(",")[0].rstrip("}"))
                        latencies.append(time.time() - sent)
                        got += 1
                        if got == n_updates:
                            return

        tasks = [asyncio.create_task(listen()) for _ in range(n_clients)]
        await asyncio.wait_for(all_connected.wait(), 120)

        def publish() -> None:  # from another thread, as the capture thread does
            for i in range(n_updates):
                bus.publish("queue", {"bench_sent": time.time(), "i": i})
                time.sleep(0.2)

        thread = threading.Thread(target=publish)
        thread.start()
        await asyncio.wait_for(asyncio.gather(*tasks), 120)
        thread.join()
    return latencies


def bench_events(url: str, app: object, client_counts: list[int], n_updates: int) -> None:
    served = 0
    for n in client_counts:
        try:
            lat = asyncio.run(_clients_round(url, app, n, n_updates))
        except (TimeoutError, httpx.HTTPError) as exc:
            print(f"/events with {n} clients: failed ({type(exc).__name__})")
            break
        worst = max(lat)
        print(
            f"/events with {n:4d} clients: {len(lat)} deliveries,"
            f" p50 {percentile(lat, 50) * 1000:.1f} ms, p99 {percentile(lat, 99) * 1000:.1f} ms,"
            f" max {worst * 1000:.1f} ms"
        )
        if worst < 1.0:
            served = n
        else:
            break
    print(f"concurrent /events clients all updated in under 1 s: {served}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--requests", type=int, default=300)
    parser.add_argument("--clients", default="10,50,100,200,400,800")
    parser.add_argument("--updates", type=int, default=5)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        app = make_app(Path(tmp), api_token=None)
        with live_server(app) as url:
            store = service(app).store
            record = store.create(
                kind=SequenceKind.CAPTURE,
                status=SequenceStatus.DONE,
                fps=30.0,
                frames_planned=1000,
            )
            store.save_skeleton(record.id, skeleton_document(1000, np.random.default_rng(0)))
            bench_skeleton(url, record.id, args.requests)
            bench_events(url, app, [int(c) for c in args.clients.split(",")], args.updates)


if __name__ == "__main__":
    main()
