"""Provenance through the service (real app, sim rig, SQLite): the stored skeleton names its
sequence and the rig calibration it was recorded with, and the TRC download its own file."""

from __future__ import annotations

import json
from pathlib import Path

from fastapi.testclient import TestClient

from drivers.config import load_rig
from stc_service.export.provenance import calibration_identity
from stc_service.store import SequenceStatus, SkeletonDocument
from tests.test_api_helpers import AUTH, make_app, service, wait_for


def test_stored_skeleton_carries_the_sequence_and_calibration_and_trc_its_name(
    tmp_path: Path,
) -> None:
    app = make_app(tmp_path)
    with TestClient(app) as client:
        response = client.post("/capture", json={"frames": 2}, headers=AUTH)
        assert response.status_code == 202, response.text
        sid = response.json()["sequence_id"]
        wait_for(lambda: client.get(f"/sequences/{sid}").json()["status"] != "capturing", 60)
        store = service(app).store
        truth = json.loads((store.files.capture_dir(sid) / "ground_truth.json").read_text())
        truth["stage"] = "final"
        store.save_skeleton(sid, SkeletonDocument.model_validate(truth))
        store.set_status(sid, SequenceStatus.DONE)

        doc = client.get(f"/sequences/{sid}/skeleton").json()
        assert doc["schema_version"] == 2 and doc["sequence_id"] == sid
        # the identity of the service's rig file, computed independently of the capture copy
        service_rig = load_rig(tmp_path / "rig-small.yaml")
        assert doc["calibration"] == calibration_identity(service_rig).model_dump()
        assert doc["calibration"]["n_cameras"] == len(service_rig.cameras) == 4

        trc = client.get(f"/sequences/{sid}/skeleton?format=trc")
        assert trc.status_code == 200
        header = trc.text.splitlines()[0].split("\t")
        assert header[-1] == f"{sid}-final.trc" != "skeleton.trc"
        assert trc.headers["content-disposition"] == f'attachment; filename="{sid}-final.trc"'
