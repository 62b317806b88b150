"""The HTTP API over TestClient (real app, real sim rig, real SQLite): every endpoint."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from drivers.config import dump_rig
from stc_service.skeleton.joints import JOINT_NAMES
from stc_service.store import SequenceKind, SequenceStatus, SkeletonDocument
from tests.rigs import small_sim_rig
from tests.test_api_helpers import AUTH, make_app, service, wait_for


@pytest.fixture
def app(tmp_path: Path) -> FastAPI:
    return make_app(tmp_path)


@pytest.fixture
def client(app: FastAPI) -> TestClient:
    with TestClient(app) as c:
        yield c  # type: ignore[misc]


def _capture(client: TestClient, frames: int = 4, **extra: object) -> str:
    response = client.post("/capture", json={"frames": frames, **extra}, headers=AUTH)
    assert response.status_code == 202, response.text
    sid = response.json()["sequence_id"]
    wait_for(lambda: client.get(f"/sequences/{sid}").json()["status"] != "capturing", 60)
    return sid


def _decode_png(data: bytes) -> np.ndarray:
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    assert image is not None, "not a PNG"
    return image


def test_health_and_openapi(client: TestClient) -> None:
    health = client.get("/healthz").json()
    assert health == {
        "status": "ok",
        "rig_open": True,
        "capturing": False,
        "processing_available": False,
        "event_clients": 0,
    }
    paths = client.get("/openapi.json").json()["paths"]
    for path in (
        "/capture",
        "/sequences",
        "/sequences/{sequence_id}",
        "/sequences/{sequence_id}/skeleton",
        "/sequences/{sequence_id}/frames/{frame_index}/mesh",
        "/sequences/{sequence_id}/frames/{frame_index}/images/{camera_id}",
        "/rig",
        "/rig/cameras/{camera_id}/thumbnail",
        "/events",
        "/healthz",
        "/metrics",
    ):
        assert path in paths, path


def test_rig_lists_every_camera_and_serves_thumbnails(client: TestClient) -> None:
    rig = client.get("/rig").json()
    assert rig["simulated"] is True and rig["capturing"] is False
    ids = [c["id"] for c in rig["cameras"]]
    assert len(ids) == 4 and len(set(ids)) == 4
    cam = rig["cameras"][0]
    assert cam["state"] == "open" and cam["backend"] == "sim" and cam["serial"]
    assert (cam["width"], cam["height"]) == (128, 68)
    thumb = client.get(cam["thumbnail_url"])
    assert thumb.status_code == 200 and thumb.headers["content-type"] == "image/png"
    image = _decode_png(thumb.content)
    assert image.shape[:2] == (68, 128)  # smaller than the thumbnail width: kept as is
    assert image.std() > 1.0  # a rendered scene, not a blank
    assert client.get("/rig/cameras/nocam/thumbnail").status_code == 404
    # the snapshot counted as grabbed frames
    assert client.get("/rig").json()["cameras"][0]["frames_grabbed"] == 1


def test_capture_records_frames_and_serves_images(client: TestClient, app: FastAPI) -> None:
    sid = _capture(client, frames=4, notes="first take")
    seq = client.get(f"/sequences/{sid}").json()
    assert seq["status"] == "captured", seq
    assert seq["frames_captured"] == 4 and seq["frames_planned"] == 4
    assert seq["notes"] == "first take" and seq["kind"] == "capture"
    assert seq["missing_views"] == [] and seq["timings"]["capture"] > 0
    capture_dir = service(app).store.files.capture_dir(sid)
    stored = cv2.cvtColor(
        cv2.imread(str(capture_dir / "frames" / "000002" / "cam00.png")), cv2.COLOR_BGR2RGB
    )
    response = client.get(f"/sequences/{sid}/frames/2/images/cam00")
    assert response.status_code == 200 and response.headers["content-type"] == "image/png"
    served = cv2.cvtColor(_decode_png(response.content), cv2.COLOR_BGR2RGB)
    np.testing.assert_array_equal(served, stored)
    assert client.get(f"/sequences/{sid}/frames/9/images/cam00").status_code == 404
    assert client.get(f"/sequences/{sid}/frames/2/images/nocam").status_code == 404
    # the capture refreshed the thumbnails and the per-camera counters
    rig = client.get("/rig").json()
    assert all(c["frames_grabbed"] >= 4 and c["last_frame_at"] for c in rig["cameras"])


def test_a_service_set_to_raw_files_records_npy_and_serves_them_as_png(tmp_path: Path) -> None:
    app = make_app(tmp_path, capture_format="npy")
    with TestClient(app) as client:
        sid = _capture(client, frames=2)
        assert client.get(f"/sequences/{sid}").json()["status"] == "captured"
        frame_dir = service(app).store.files.capture_dir(sid) / "frames" / "000001"
        stored = {f.suffix for f in frame_dir.iterdir()}
        plates = {f.suffix for f in (frame_dir.parent.parent / "background").iterdir()}
        response = client.get(f"/sequences/{sid}/frames/1/images/cam00")
    assert stored == {".npy"}
    assert plates == {".png"}  # the capture directory's contract: background/<camera>.png
    assert response.status_code == 200 and response.headers["content-type"] == "image/png"
    served = cv2.cvtColor(_decode_png(response.content), cv2.COLOR_BGR2RGB)
    np.testing.assert_array_equal(served, np.load(frame_dir / "cam00.npy"))


def test_seconds_are_turned_into_frames_at_the_rig_rate(client: TestClient) -> None:
    response = client.post("/capture", json={"seconds": 0.2}, headers=AUTH)
    assert response.status_code == 202
    body = response.json()
    assert body["fps"] == 15.0 and body["frames"] == 3
    wait_for(lambda: client.get(body["sequence_url"]).json()["status"] == "captured", 60)


def test_second_capture_while_one_runs_is_409(client: TestClient) -> None:
    first = client.post("/capture", json={"frames": 12, "fps": 15}, headers=AUTH)
    assert first.status_code == 202
    second = client.post("/capture", json={"frames": 2}, headers=AUTH)
    assert second.status_code == 409
    assert first.json()["sequence_id"] in second.json()["detail"]
    sid = first.json()["sequence_id"]
    # a running capture cannot be deleted either
    assert client.delete(f"/sequences/{sid}", headers=AUTH).status_code == 409
    wait_for(lambda: client.get(f"/sequences/{sid}").json()["status"] == "captured", 60)
    assert client.post("/capture", json={"frames": 2}, headers=AUTH).status_code == 202


@pytest.mark.parametrize(
    "body, reason",
    [
        ({"frames": 3, "seconds": 1}, "exactly one of"),
        ({"action": "arm-stretch"}, "exactly one of"),
        ({"frames": 0}, "greater than or equal to 1"),
        ({"frames": 3, "fps": -5}, "greater than or equal to 0.1"),
        ({"frames": 3, "action": "../../etc"}, "pattern"),
        ({"frames": 3, "colour": "red"}, "Extra inputs"),
        ({"frames": 100_000}, "limit"),
        ({"frames": 3, "action": "moonwalk"}, "unknown action"),
    ],
)
def test_bad_capture_bodies_are_422_with_reasons(
    client: TestClient, body: dict[str, object], reason: str
) -> None:
    response = client.post("/capture", json=body, headers=AUTH)
    assert response.status_code == 422
    assert reason in json.dumps(response.json())
    assert client.get("/sequences").json()["total"] == 0


def test_writes_need_the_token(client: TestClient) -> None:
    assert client.post("/capture", json={"frames": 2}).status_code == 401
    wrong = client.post("/capture", json={"frames": 2}, headers={"Authorization": "Bearer nope"})
    assert wrong.status_code == 403
    assert "nope" not in wrong.text
    basic = client.post("/capture", json={"frames": 2}, headers={"Authorization": "Basic eDp5"})
    assert basic.status_code == 401
    assert client.delete("/sequences/20260101T000000-abcdef").status_code == 401
    assert client.post("/sequences", content=b"x").status_code == 401
    assert client.get("/sequences").status_code == 200  # reads are open by default
    assert client.get("/sequences").json()["total"] == 0


def test_protected_reads_accept_header_or_cookie(tmp_path: Path) -> None:
    app = make_app(tmp_path, protect_reads=True)
    with TestClient(app) as client:
        assert client.get("/sequences").status_code == 401
        assert client.get("/rig", headers={"Authorization": "Bearer bad"}).status_code == 403
        assert client.get("/sequences", headers=AUTH).status_code == 200
        client.cookies.set("stc_token", AUTH["Authorization"].split()[1])
        assert client.get("/rig").status_code == 200
        assert client.get("/healthz").status_code == 200  # probes stay open
        # the cookie never authorises writes (cross-site requests carry cookies)
        assert client.post("/capture", json={"frames": 2}).status_code == 401


def test_unknown_sequences_are_404(client: TestClient) -> None:
    for sid in ("20260101T000000-abcdef", "nope", "..%2F..%2Fetc"):
        assert client.get(f"/sequences/{sid}").status_code == 404
        assert client.get(f"/sequences/{sid}/skeleton").status_code == 404
        assert client.get(f"/sequences/{sid}/frames/0/mesh").status_code == 404
        assert client.get(f"/sequences/{sid}/frames/0/images/cam00").status_code == 404
        assert client.delete(f"/sequences/{sid}", headers=AUTH).status_code == 404
    assert client.get("/sequences/x/frames/-1/mesh").status_code == 422
    assert client.get("/sequences?status=bogus").status_code == 422
    assert client.get("/sequences?limit=0").status_code == 422


def test_list_pages_and_filters(client: TestClient, app: FastAPI) -> None:
    store = service(app).store
    made = [
        store.create(kind=SequenceKind.CAPTURE, status=SequenceStatus.CAPTURED, fps=30).id
        for _ in range(5)
    ]
    store.set_status(made[1], SequenceStatus.FAILED, "disk full")
    page = client.get("/sequences?limit=2&offset=0").json()
    assert page["total"] == 5 and len(page["items"]) == 2
    rest = client.get("/sequences?limit=10&offset=2").json()["items"]
    assert len(rest) == 3
    assert {i["id"] for i in page["items"]} | {i["id"] for i in rest} == set(made)
    failed = client.get("/sequences?status=failed").json()
    assert failed["total"] == 1 and failed["items"][0]["id"] == made[1]


def _truth_document(client: TestClient, app: FastAPI, sid: str, stage: str) -> SkeletonDocument:
    truth = service(app).store.files.capture_dir(sid) / "ground_truth.json"
    doc = json.loads(truth.read_text())
    doc["stage"] = stage
    return SkeletonDocument.model_validate(doc)


def test_skeleton_is_202_until_stored_then_json_and_csv(client: TestClient, app: FastAPI) -> None:
    sid = _capture(client, frames=3)
    pending = client.get(f"/sequences/{sid}/skeleton")
    assert pending.status_code == 202
    body = pending.json()
    assert body["status"] == "captured" and "switched off" in body["message"]
    store = service(app).store
    truth = _truth_document(client, app, sid, "final")
    store.save_skeleton(sid, truth)
    store.set_status(sid, SequenceStatus.DONE)
    got = client.get(f"/sequences/{sid}/skeleton")
    assert got.status_code == 200
    doc = got.json()
    assert doc["joint_names"] == list(JOINT_NAMES) and doc["stage"] == "final"
    assert len(doc["frames"]) == 3
    head = np.array(doc["frames"][0]["joints"][3])
    assert 1.4 < head[2] < 1.9  # the standing actor's head, world metres, +z up
    csv = client.get(f"/sequences/{sid}/skeleton?format=csv")
    assert csv.status_code == 200 and csv.headers["content-type"].startswith("text/csv")
    lines = csv.text.strip().splitlines()
    # columns: frame, t, then x, y, z, confidence per joint
    assert len(lines) == 4 and float(lines[1].split(",")[2 + 4 * 3 + 2]) == pytest.approx(
        head[2], abs=1e-5
    )
    bvh = client.get(f"/sequences/{sid}/skeleton?format=bvh")
    assert bvh.status_code == 200 and bvh.text.startswith("HIERARCHY")
    assert bvh.headers["content-disposition"].endswith('-final.bvh"')
    glb = client.get(f"/sequences/{sid}/skeleton?format=gltf")
    assert glb.status_code == 200 and glb.content[:4] == b"glTF"
    missing = client.get(f"/sequences/{sid}/skeleton?stage=aligned")
    assert missing.status_code == 404 and "final" in missing.json()["detail"]
    assert client.get(f"/sequences/{sid}/skeleton?stage=bogus").status_code == 422
    assert client.get(f"/sequences/{sid}/skeleton?format=xml").status_code == 422


def test_failed_processing_is_a_409_with_the_reason(client: TestClient, app: FastAPI) -> None:
    store = service(app).store
    sid = store.create(kind=SequenceKind.CAPTURE, status=SequenceStatus.CAPTURED, fps=30).id
    store.set_status(sid, SequenceStatus.FAILED, "no silhouettes found")
    response = client.get(f"/sequences/{sid}/skeleton")
    assert response.status_code == 409 and "no silhouettes found" in response.json()["detail"]
    # without a worker queue an explicit processing request is refused, state unchanged
    assert client.post(f"/sequences/{sid}/process", headers=AUTH).status_code == 409
    assert client.get(f"/sequences/{sid}").json()["status"] == "failed"


def test_delete_removes_the_files(client: TestClient, app: FastAPI) -> None:
    sid = _capture(client, frames=2)
    folder = service(app).store.files.sequence_dir(sid)
    assert (folder / "capture" / "frames" / "000001").is_dir()
    assert client.delete(f"/sequences/{sid}", headers=AUTH).status_code == 204
    assert not folder.exists()
    assert client.get(f"/sequences/{sid}").json()["status"] == "deleted"
    assert client.get(f"/sequences/{sid}/frames/0/images/cam00").status_code == 404
    assert client.get(f"/sequences/{sid}/skeleton").status_code == 404
    assert client.delete(f"/sequences/{sid}", headers=AUTH).status_code == 404
    assert client.get("/sequences").json()["total"] == 0


def test_metrics_are_prometheus_text(client: TestClient) -> None:
    _capture(client, frames=2)
    client.get("/sequences/nope")
    response = client.get("/metrics")
    assert response.headers["content-type"].startswith("text/plain; version=0.0.4")
    values: dict[str, float] = {}
    for line in response.text.splitlines():
        if line and not line.startswith("#"):
            name, value = line.rsplit(" ", 1)
            values[name] = float(value)
    assert values['stc_sequences{status="captured"}'] == 1
    assert values["stc_captures_started_total"] == 1
    assert values["stc_frame_sets_written_total"] == 2
    assert values['stc_camera_frames_grabbed_total{camera="cam00"}'] >= 2
    key = 'stc_http_requests_total{method="GET",route="/sequences/{sequence_id}",status="404"}'
    assert values[key] == 1


def test_a_rig_whose_cameras_are_absent_still_serves_and_explains(tmp_path: Path) -> None:
    rig = small_sim_rig(n_cameras=2, scale=0.0625)
    absent = rig.model_copy(
        update={
            "cameras": tuple(
                c.model_copy(update={"backend": "v4l2", "serial": f"/dev/stc-absent-{i}"})
                for i, c in enumerate(rig.cameras)
            )
        }
    )
    path = tmp_path / "absent.yaml"
    dump_rig(absent, path)
    with TestClient(make_app(tmp_path, rig=path)) as client:
        assert client.get("/healthz").status_code == 200
        cameras = client.get("/rig").json()["cameras"]
        assert all(c["state"] == "closed" for c in cameras)
        response = client.post("/capture", json={"frames": 2}, headers=AUTH)
        if response.status_code == 202:  # the rig exists; every camera fails to arm
            sid = response.json()["sequence_id"]
            seq = wait_for(
                lambda: (s := client.get(f"/sequences/{sid}").json())["status"] == "failed" and s,
                30,
            )
            assert "no camera could be armed" in seq["message"]
        else:
            assert response.status_code == 409 and "could not be opened" in response.text
        assert client.post("/capture", json={"frames": 2}, headers=AUTH).status_code in (202, 409)
