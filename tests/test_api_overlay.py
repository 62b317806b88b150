"""GET /sequences/{id}/overlay.png: a recorded take's skeleton drawn over one camera's image,
the joints where the rig's calibration puts them (projected here independently, with
OpenCV), and a reason for each request it cannot serve."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
from fastapi.testclient import TestClient

from drivers.config import load_rig
from stc_service.jobs.events import JobEvent
from stc_service.skeleton.sequence import SkeletonSequence
from tests.test_api_helpers import AUTH, make_app, service, wait_for

N_FRAMES = 3


def test_overlay_png_puts_the_joints_where_the_calibration_projects_them(tmp_path: Path) -> None:
    app = make_app(tmp_path)  # 4 sim cameras at 128x68
    with TestClient(app) as client:
        started = client.post("/capture", json={"frames": N_FRAMES}, headers=AUTH)
        assert started.status_code == 202
        sid = started.json()["sequence_id"]
        store = service(app).store
        wait_for(lambda: store.get(sid).status.value == "captured", 60)
        capture_dir = store.files.capture_dir(sid)
        truth = json.loads((capture_dir / "ground_truth.json").read_text())
        # the worker queue reports the take's skeleton (here: the simulator's truth)
        service(app).pipeline.on_event(
            JobEvent(
                kind="skeleton",
                sequence=sid,
                stage="final",
                skeleton=SkeletonSequence.from_dict({**truth, "stage": "final"}),
            )
        )
        rig = load_rig(capture_dir / "rig.yaml")
        checked = 0
        for cam in rig.cameras[:2]:
            frame = 1
            response = client.get(
                f"/sequences/{sid}/overlay.png", params={"camera": cam.id, "frame": frame}
            )
            assert response.status_code == 200 and response.headers["content-type"] == "image/png"
            drawn = cv2.cvtColor(
                cv2.imdecode(np.frombuffer(response.content, np.uint8), cv2.IMREAD_COLOR),
                cv2.COLOR_BGR2RGB,
            )
            raw = client.get(f"/sequences/{sid}/frames/{frame}/images/{cam.id}")
            plain = cv2.imdecode(np.frombuffer(raw.content, np.uint8), cv2.IMREAD_COLOR)
            assert drawn.shape == plain.shape == (cam.height, cam.width, 3)
            joints = np.asarray(truth["frames"][frame]["joints"], dtype=np.float64)
            rvec, _ = cv2.Rodrigues(cam.R_array)
            uv, _ = cv2.projectPoints(joints, rvec, cam.t_array, cam.K_array, cam.dist_array)
            pixels = np.round(uv.reshape(-1, 2)).astype(int)
            inside = (
                (pixels[:, 0] >= 0)
                & (pixels[:, 1] >= 0)
                & (pixels[:, 0] < cam.width)
                & (pixels[:, 1] < cam.height)
            )
            white = [
                bool((drawn[v, u] >= 240).all())
                for (u, v), ok in zip(pixels, inside, strict=True)
                if ok
            ]
            assert len(white) >= 15 and all(white), (cam.id, white)  # joints are white dots
            changed = np.abs(drawn.astype(int) - plain[..., ::-1].astype(int)).max(axis=2) > 0
            assert 0.002 < changed.mean() < 0.2  # bones and dots over the image, not a new one
            checked += len(white)
        assert checked >= 30

        cases = {
            "camera": ({"camera": "cam99", "frame": 1}, 404, "not in the rig"),
            "frame": ({"camera": rig.cameras[0].id, "frame": 99}, 404, "no frame 99"),
            "stage": (
                {"camera": rig.cameras[0].id, "frame": 1, "stage": "aligned"},
                404,
                "no aligned",
            ),
        }
        for name, (params, code, words) in cases.items():
            bad = client.get(f"/sequences/{sid}/overlay.png", params=params)
            assert bad.status_code == code and words in bad.json()["detail"], (name, bad.text)
        invalid = client.get(
            f"/sequences/{sid}/overlay.png", params={"camera": "cam00", "frame": 1, "stage": "x"}
        )
        assert invalid.status_code == 422
        assert client.get(f"/sequences/{sid}/overlay.png", params={"frame": 1}).status_code == 422
        unknown = client.get("/sequences/nope/overlay.png", params={"camera": "c", "frame": 0})
        assert unknown.status_code == 404
