"""``GET /sequences/{id}/frames/{k}/contact-sheet``: the picture an operator opens for a
frame that failed, drawn from the stored take."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from fastapi.testclient import TestClient

from tests.test_api_helpers import AUTH, make_app, wait_for, write_small_rig


def test_a_captured_frame_has_a_contact_sheet_and_bad_requests_say_why(tmp_path: Path) -> None:
    app = make_app(tmp_path, rig=write_small_rig(tmp_path, n_cameras=8))  # enough for a hull
    with TestClient(app) as client:
        sid = client.post("/capture", json={"frames": 2}, headers=AUTH).json()["sequence_id"]
        wait_for(lambda: client.get(f"/sequences/{sid}").json()["status"] != "capturing", 60)

        reply = client.get(f"/sequences/{sid}/frames/1/contact-sheet", headers=AUTH)
        assert reply.status_code == 200, reply.text
        assert reply.headers["content-type"] == "image/png"
        sheet = cv2.imdecode(np.frombuffer(reply.content, np.uint8), cv2.IMREAD_COLOR)
        assert sheet is not None and sheet.shape[0] > 100 and sheet.shape[1] > 200
        # the 8 views all see the actor: tinted silhouettes and a green outline
        assert (sheet[:, :, 1] > 200).sum() > 100
        assert "0 views miss the trunk" in reply.headers["x-stc-verdict"]

        missing = client.get(f"/sequences/{sid}/frames/9/contact-sheet", headers=AUTH)
        assert missing.status_code == 404 and "has frames 0..1" in missing.json()["detail"]
        assert str(tmp_path) not in missing.text
        unknown = client.get("/sequences/nope/frames/0/contact-sheet", headers=AUTH)
        assert unknown.status_code == 404
