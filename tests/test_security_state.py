"""No phantom state: failures while creating or capturing a sequence leave the store and the
disk in agreement, failed sequences can be deleted, an operator can stop a take, and no
response names a server path."""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from drivers.recording import complete_frames
from tests.test_api_helpers import AUTH, make_app, service, wait_for

pytestmark = pytest.mark.security


@pytest.fixture
def app(tmp_path: Path) -> FastAPI:
    return make_app(tmp_path)


@pytest.fixture
def client(app: FastAPI) -> Iterator[TestClient]:
    with TestClient(app) as c:
        yield c


def _status(client: TestClient, sid: str) -> str:
    return str(client.get(f"/sequences/{sid}").json()["status"])


def test_stop_ends_a_capture_keeping_its_complete_frame_sets(
    client: TestClient, app: FastAPI
) -> None:
    assert client.post("/capture/stop", headers=AUTH).status_code == 409  # nothing to stop
    started = client.post("/capture", json={"frames": 600, "fps": 15}, headers=AUTH)
    assert started.status_code == 202
    sid = started.json()["sequence_id"]
    wait_for(lambda: client.get(f"/sequences/{sid}").json()["frames_captured"] >= 3, 60)
    assert client.post("/capture/stop").status_code == 401  # a write like any other
    stopped = client.post("/capture/stop", headers=AUTH)
    assert stopped.status_code == 200, stopped.text
    body = stopped.json()
    assert body["sequence_id"] == sid and body["frames_planned"] == 600
    assert 3 <= body["frames"] < 600
    assert body["status"] == "captured"  # kept for processing, not "interrupted"
    on_disk = complete_frames(service(app).store.files.capture_dir(sid))
    assert on_disk == list(range(body["frames"]))  # every kept frame set is complete on disk
    detail = client.get(f"/sequences/{sid}").json()
    assert detail["frames_captured"] == len(on_disk)
    assert client.post("/capture/stop", headers=AUTH).status_code == 409
    # the rig is free again
    again = client.post("/capture", json={"frames": 1}, headers=AUTH)
    assert again.status_code == 202


def test_an_unwritable_sequences_folder_leaves_no_phantom_row(
    client: TestClient, app: FastAPI
) -> None:
    files = service(app).store.files
    data_dir = str(files.data_dir)
    shutil.rmtree(files.sequences_root)
    files.sequences_root.write_text("not a folder")
    try:
        reply = client.post("/capture", json={"frames": 2}, headers=AUTH)
        assert reply.status_code == 507, reply.text
        assert "STC_DATA_DIR" in reply.json()["detail"]
        assert data_dir not in reply.text
        listing = client.get("/sequences?limit=500").json()
        assert listing["total"] == 0, listing  # no row stuck in "capturing"
    finally:
        files.sequences_root.unlink()
        files.sequences_root.mkdir()
    assert client.post("/capture", json={"frames": 1}, headers=AUTH).status_code == 202


def test_a_disk_failure_mid_capture_counts_what_is_on_disk_and_can_be_deleted(
    client: TestClient, app: FastAPI
) -> None:
    store = service(app).store
    data_dir = str(store.files.data_dir)
    started = client.post("/capture", json={"frames": 600, "fps": 15}, headers=AUTH)
    sid = started.json()["sequence_id"]
    frames = store.files.capture_dir(sid) / "frames"
    wait_for(lambda: frames.is_dir(), 30)
    # frame set 8 cannot be put in place: a file sits where its folder goes
    (frames / "000008").write_text("in the way")
    wait_for(lambda: _status(client, sid) == "failed", 60)
    detail = client.get(f"/sequences/{sid}").json()
    on_disk = complete_frames(store.files.capture_dir(sid))
    assert on_disk == list(range(8))
    assert detail["frames_captured"] == len(on_disk) == 8
    assert "capture failed" in detail["message"]
    assert data_dir not in client.get(f"/sequences/{sid}").text  # no server paths
    assert "capture/frames/000008" in detail["message"]  # relative to the sequence
    for reply in (
        client.get(f"/sequences/{sid}/skeleton"),
        client.get("/sequences"),
        client.post(f"/sequences/{sid}/process", headers=AUTH),
    ):
        assert reply.status_code < 500 and data_dir not in reply.text
    assert client.delete(f"/sequences/{sid}", headers=AUTH).status_code == 204
    assert not store.files.sequence_dir(sid).exists()
    assert _status(client, sid) == "deleted"
    # the failed take left no camera armed: the next one records
    again = client.post("/capture", json={"frames": 2}, headers=AUTH).json()["sequence_id"]
    wait_for(lambda: _status(client, again) != "capturing", 60)
    assert _status(client, again) == "captured", client.get(f"/sequences/{again}").json()
