"""A data directory that really runs out of space (a small tmpfs, ENOSPC from the kernel):
the take fails with a reason, the store agrees with the complete frame sets on disk, nothing
answers 5xx, and deleting the failed take frees the space for the next one."""

from __future__ import annotations

import subprocess
from collections.abc import Iterator
from pathlib import Path

import cv2
import pytest
from fastapi.testclient import TestClient

from drivers.recording import complete_frames
from tests.test_api_helpers import AUTH, make_app, service, wait_for

pytestmark = pytest.mark.security

VOLUME_BYTES = 2 * 1024 * 1024
"""The whole data directory (database included): room for a few dozen small frame sets."""


@pytest.fixture
def small_volume(tmp_path: Path) -> Iterator[Path]:
    mount_point = tmp_path / "data"
    mount_point.mkdir()
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={VOLUME_BYTES},mode=0700", "tmpfs", mount_point],
        capture_output=True,
        text=True,
        check=False,
    )
    if mounted.returncode != 0:
        pytest.skip(f"a small tmpfs cannot be mounted here (needs root): {mounted.stderr.strip()}")
    try:
        yield mount_point
    finally:
        subprocess.run(["umount", "-l", mount_point], check=False)


def test_a_full_disk_fails_the_take_cleanly_and_delete_frees_it(
    tmp_path: Path, small_volume: Path
) -> None:
    app = make_app(tmp_path, data_dir=small_volume)
    with TestClient(app) as client:
        started = client.post("/capture", json={"frames": 3000, "fps": 30}, headers=AUTH)
        assert started.status_code == 202, started.text
        sid = started.json()["sequence_id"]
        detail = wait_for(
            lambda: (d := client.get(f"/sequences/{sid}").json())["status"] != "capturing" and d,
            120,
        )
        assert detail["status"] == "failed", detail
        assert "space" in detail["message"].lower(), detail["message"]
        assert str(small_volume) not in detail["message"]  # no server paths

        capture_dir = service(app).store.files.capture_dir(sid)
        on_disk = complete_frames(capture_dir)
        assert 1 <= len(on_disk) < 3000
        assert detail["frames_captured"] == len(on_disk)
        assert on_disk == list(range(len(on_disk)))  # no gap: complete sets are a prefix
        last = capture_dir / "frames" / f"{on_disk[-1]:06d}"
        for image in last.iterdir():  # the last kept set is whole, not truncated
            assert cv2.imread(str(image)) is not None, image.name

        for reply in (
            client.get("/sequences"),
            client.get(f"/sequences/{sid}/skeleton"),
            client.get("/healthz"),
            client.post("/capture", json={"frames": 1}, headers=AUTH),
        ):
            assert reply.status_code < 500, (reply.request.url, reply.text)
        wait_for(lambda: client.get("/rig").json().get("capturing") is not True, 30)

        assert client.delete(f"/sequences/{sid}", headers=AUTH).status_code == 204
        assert not capture_dir.exists()
        again = client.post("/capture", json={"frames": 2}, headers=AUTH)
        assert again.status_code == 202, again.text
        new = again.json()["sequence_id"]
        done = wait_for(
            lambda: (d := client.get(f"/sequences/{new}").json())["status"] != "capturing" and d,
            60,
        )
        assert done["status"] in ("captured", "done"), done
        assert done["frames_captured"] == 2
