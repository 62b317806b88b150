"""Hostile requests over HTTP: cross-site writes, unauthenticated bodies, huge or non-finite
numbers, large echoes, security headers. Every answer is a 4xx with a reason, never a 5xx.
"""

from __future__ import annotations

import json
import re
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import psutil
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from stc_service.api.startup import StartupError
from tests.test_api_helpers import AUTH, UPLOAD, live_server, make_app, wait_for

pytestmark = pytest.mark.security

EVIL = "http://evil.example"


@pytest.fixture(scope="module")
def open_app(tmp_path_factory: pytest.TempPathFactory) -> FastAPI:
    """The service with no API token (the case a cross-site page can exploit)."""
    return make_app(tmp_path_factory.mktemp("open"), api_token=None, max_capture_frames=6)


@pytest.fixture(scope="module")
def open_client(open_app: FastAPI) -> Iterator[TestClient]:
    with TestClient(open_app) as client:
        yield client


@pytest.fixture(scope="module")
def token_url(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    app = make_app(tmp_path_factory.mktemp("token"), max_capture_frames=6, max_upload_mb=1.0)
    with live_server(app) as url:
        yield url


def _sequences(client: TestClient) -> int:
    return int(client.get("/sequences").json()["total"])


def test_cross_site_writes_are_refused_without_a_token(open_client: TestClient) -> None:
    before = _sequences(open_client)
    attempts = [
        # a page elsewhere posting a "simple" request (no pre-flight): text/plain, forms
        ("/sequences", {"Content-Type": "text/plain", "Origin": EVIL}, b"x" * 100, 403),
        ("/capture", {"Content-Type": "text/plain", "Origin": EVIL}, b'{"frames":1}', 403),
        ("/capture", {"Sec-Fetch-Site": "cross-site"}, b'{"frames":1}', 403),
        ("/capture", {"Origin": "null", "Content-Type": "application/json"}, b"{}", 403),
        # no browser marks, but a content type a page can send without asking: 415
        ("/sequences", {"Content-Type": "text/plain"}, b"x" * 100, 415),
        ("/capture", {"Content-Type": "application/x-www-form-urlencoded"}, b"frames=1", 415),
        ("/capture", {}, b'{"frames":1}', 415),
    ]
    for path, headers, body, expected in attempts:
        response = open_client.post(path, content=body, headers=headers)
        assert response.status_code == expected, (path, headers, response.text)
        assert response.json()["detail"]
    form = open_client.post(
        "/sequences/20260101T000000-abcdef/process",
        data={"a": "b"},
        headers={"Origin": EVIL},
    )
    assert form.status_code == 403
    form = open_client.post("/sequences/20260101T000000-abcdef/process", data={"a": "b"})
    assert form.status_code == 415
    assert _sequences(open_client) == before  # nothing was created
    # the status page's own requests (same origin, JSON) still work
    same = open_client.post(
        "/capture",
        json={"frames": 1},
        headers={"Origin": "http://testserver", "Sec-Fetch-Site": "same-origin"},
    )
    assert same.status_code == 202, same.text
    sid = same.json()["sequence_id"]
    wait_for(lambda: open_client.get(f"/sequences/{sid}").json()["status"] == "captured", 60)


def test_a_non_loopback_bind_without_token_refuses_to_start(tmp_path: Path) -> None:
    app = make_app(tmp_path, api_token=None, host="0.0.0.0")
    with pytest.raises(StartupError, match="STC_API_TOKEN"), TestClient(app):
        pass
    allowed = make_app(tmp_path, api_token=None, host="0.0.0.0", allow_open_bind=True)
    with TestClient(allowed) as client:
        assert client.get("/healthz").status_code == 200
    # the command line says it in one line, exit status 2
    env = {"PATH": "/usr/bin:/bin", "STC_DATA_DIR": str(tmp_path / "cli-data")}
    result = subprocess.run(
        [sys.executable, "-m", "stc_service.cli", "serve", "--host", "0.0.0.0", "--port", "0"],
        capture_output=True,
        text=True,
        timeout=120,
        env={**env, "PYTHONPATH": str(Path(__file__).resolve().parents[1])},
    )
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "STC_API_TOKEN" in lines[0], result.stderr


def _send_headers_only(url: str, path: str, headers: dict[str, str]) -> tuple[int, float]:
    """Send a request's headers but none of its declared body; (status, seconds to answer)."""
    host, port = url.removeprefix("http://").split(":")
    lines = [f"POST {path} HTTP/1.1", f"Host: {host}:{port}"]
    lines += [f"{k}: {v}" for k, v in headers.items()]
    started = time.monotonic()
    with socket.create_connection((host, int(port)), timeout=10) as sock:
        sock.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
        head = sock.recv(4096).decode("latin-1")
    return int(head.split()[1]), time.monotonic() - started


def test_auth_and_size_are_checked_before_the_body_is_read(token_url: str) -> None:
    big = str(150 * 2**20)
    status, seconds = _send_headers_only(
        token_url, "/capture", {"Content-Type": "application/json", "Content-Length": big}
    )
    assert status == 401 and seconds < 5  # answered without waiting for 150 MB
    status, _ = _send_headers_only(
        token_url,
        "/sequences",
        {"Content-Type": "application/octet-stream", "Content-Length": big},
    )
    assert status == 401
    # authorised, but over the route's cap: 413 before reading it
    status, _ = _send_headers_only(
        token_url, "/capture", {**AUTH, "Content-Type": "application/json", "Content-Length": big}
    )
    assert status == 413
    status, _ = _send_headers_only(token_url, "/sequences", {**UPLOAD, "Content-Length": big})
    assert status == 413
    # a chunked body with no length is counted as it arrives
    chunked = httpx.post(
        f"{token_url}/capture",
        content=iter([b'{"notes": "', b"x" * 100_000, b'", "frames": 1}']),
        headers={**AUTH, "Content-Type": "application/json"},
        timeout=30,
    )
    assert chunked.status_code == 413, chunked.text
    # memory: 30 unauthenticated 8 MB bodies cost the server (this process) little
    process = psutil.Process()
    body = b'{"notes": "' + b"x" * (8 * 2**20) + b'"}'
    with httpx.Client(base_url=token_url, timeout=30) as client:
        client.post("/capture", content=body, headers={"Content-Type": "application/json"})
        rss_before = process.memory_info().rss
        for _ in range(30):
            reply = client.post(
                "/capture", content=body, headers={"Content-Type": "application/json"}
            )
            assert reply.status_code == 401
        growth = process.memory_info().rss - rss_before
    assert growth < 40 * 2**20, f"RSS grew {growth / 2**20:.0f} MiB"


def test_422s_do_not_echo_large_inputs(token_url: str) -> None:
    notes = "n" * 60_000  # under the body cap, over the notes limit
    reply = httpx.post(
        f"{token_url}/capture", json={"frames": 1, "notes": notes}, headers=AUTH, timeout=30
    )
    assert reply.status_code == 422
    assert len(reply.content) < 4000, len(reply.content)
    assert "max_length" in reply.text or "at most" in reply.text


NON_FINITE = [
    '{"frames": 2, "fps": NaN}',
    '{"frames": 2, "fps": Infinity}',
    '{"seconds": NaN}',
    '{"seconds": -Infinity}',
    '{"frames": 2, "fps": 1e-300}',
    '{"frames": 1e400}',
    '{"seconds": 1e308, "fps": 1e308}',
    '{"frames": 99999999999999999999999999999999}',
    '{"frames": 2, "action": "' + "a" * 5000 + '"}',
]


@pytest.mark.parametrize("body", NON_FINITE)
def test_non_finite_huge_and_tiny_numbers_are_422(token_url: str, body: str) -> None:
    reply = httpx.post(
        f"{token_url}/capture",
        content=body,
        headers={**AUTH, "Content-Type": "application/json"},
        timeout=30,
    )
    assert reply.status_code == 422, reply.text
    json.loads(reply.text)  # valid JSON (no bare NaN)
    assert len(reply.content) < 4000


def test_import_fps_must_be_a_usable_rate(token_url: str) -> None:
    for fps in ("1e-300", "nan", "inf", "0"):
        reply = httpx.post(
            f"{token_url}/sequences?fps={fps}", content=b"x", headers=UPLOAD, timeout=30
        )
        assert reply.status_code == 422, (fps, reply.text)


def test_status_page_headers_and_no_cdn(token_url: str) -> None:
    page = httpx.get(token_url + "/", timeout=30)
    assert page.status_code == 200
    csp = page.headers["content-security-policy"]
    directives = dict(d.strip().split(" ", 1) for d in csp.split(";"))
    assert directives["script-src"] == "'self'"  # no inline script, no other host
    assert "unsafe" not in csp
    assert directives["frame-ancestors"] == "'none'"
    assert page.headers["x-content-type-options"] == "nosniff"
    assert "<script>" not in page.text  # every script is a file of /static
    links = re.findall(r'(?:src|href)="([^"]*)"', page.text)
    assert links and all(u.startswith(("/", "#", token_url)) for u in links), links
    for path in ("/sequences", "/static/app.js", "/openapi.json"):
        assert httpx.get(token_url + path).headers["x-content-type-options"] == "nosniff"
    docs = httpx.get(token_url + "/docs", follow_redirects=True, timeout=30)
    assert docs.status_code == 200 and docs.json()["openapi"].startswith("3.")
    assert "cdn" not in docs.text.lower()
    assert httpx.get(token_url + "/redoc").status_code == 404


def test_the_page_token_is_an_httponly_cookie_for_reads_only(tmp_path: Path) -> None:
    app = make_app(tmp_path, protect_reads=True)
    with TestClient(app) as client:
        assert client.post("/session").status_code == 401
        reply = client.post("/session", headers=AUTH)
        assert reply.status_code == 204
        cookie = reply.headers["set-cookie"].lower()
        assert "httponly" in cookie and "samesite=strict" in cookie
        assert client.get("/sequences").status_code == 200  # the cookie lets reads through
        assert client.post("/capture", json={"frames": 1}).status_code == 401  # not writes
        script = client.get("/static/app.js").text
        assert "localStorage" not in script.replace("never in localStorage", "")
        assert "document.cookie" not in script
