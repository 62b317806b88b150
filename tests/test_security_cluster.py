"""The embedded Dask cluster is no way in: loopback only, TLS with this run's own
credentials, no dashboard unless asked; the service's process tree listens on loopback only.
"""

from __future__ import annotations

import ipaddress
import subprocess
import sys
import textwrap
from collections.abc import Iterator
from pathlib import Path

import httpx
import psutil
import pytest

from stc_service.jobs.cluster import ClusterConfig
from stc_service.jobs.queue import WorkerQueue
from tests.test_api_helpers import live_server, make_app

pytestmark = pytest.mark.security

INTRUDER = textwrap.dedent(
    """
    import os, sys
    from distributed import Client
    from distributed.security import Security
    host_port = sys.argv[1]
    attempts = [
        ("tcp://" + host_port, None),
        ("tls://" + host_port, None),
        ("tls://" + host_port, Security.temporary()),  # a certificate of its own
    ]
    for address, security in attempts:
        try:
            client = Client(address, security=security, timeout=3, set_as_default=False)
        except Exception as exc:  # refused: what we want
            print("refused", address, type(exc).__name__, flush=True)
            continue
        pids = client.run(os.getpid)
        print("RAN CODE", address, pids, flush=True)
        client.close()
    """
)


@pytest.fixture(scope="module")
def queue() -> Iterator[WorkerQueue]:
    with WorkerQueue(ClusterConfig(workers=1)) as q:
        yield q


def _listening(process: psutil.Process) -> list[tuple[int, str, int]]:
    """(pid, ip, port) of every listening TCP socket of ``process`` and its children."""
    found = []
    for proc in [process, *process.children(recursive=True)]:
        for conn in proc.net_connections(kind="inet"):
            if conn.status == psutil.CONN_LISTEN:
                found.append((proc.pid, conn.laddr.ip, conn.laddr.port))
    return found


def test_a_second_local_process_cannot_run_code_through_the_cluster(
    queue: WorkerQueue,
) -> None:
    address = queue.client.scheduler.address
    assert address.startswith("tls://127.0.0.1:"), address
    # the service itself can run work there
    assert queue.client.submit(sum, [1, 2, 3]).result(timeout=30) == 6
    host_port = address.removeprefix("tls://")
    result = subprocess.run(
        [sys.executable, "-c", INTRUDER, host_port],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert "RAN CODE" not in result.stdout, result.stdout
    assert result.stdout.count("refused") == 3, result.stdout + result.stderr


def test_the_service_process_tree_listens_on_loopback_only(
    queue: WorkerQueue, tmp_path: Path
) -> None:
    cluster = queue._cluster
    assert cluster is not None
    # Dask's HTTP server always listens (on loopback); with no dashboard it serves nothing
    http_port = cluster.scheduler.service_ports["dashboard"]
    for page in ("/status", "/info/main/workers.html", "/json/identity.json", "/metrics"):
        reply = httpx.get(f"http://127.0.0.1:{http_port}{page}", timeout=10)
        assert reply.status_code == 404, (page, reply.status_code)
    with live_server(make_app(tmp_path)) as url:
        sockets = _listening(psutil.Process())
        ports = {port for _, _, port in sockets}
        assert int(url.rsplit(":", 1)[1]) in ports  # the API itself is seen
        assert int(queue.client.scheduler.address.rsplit(":", 1)[1]) in ports
        # scheduler, nanny, worker (in child processes) and the API
        assert len({pid for pid, _, _ in sockets}) >= 2, sockets
        outside = [s for s in sockets if not ipaddress.ip_address(s[1]).is_loopback]
        assert outside == [], outside
