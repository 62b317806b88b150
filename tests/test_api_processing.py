"""Capture -> worker queue (real embedded Dask cluster) -> skeleton, through the API; the
skeleton is compared with the simulator's ground truth."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from stc_service.jobs.processor import create_processor
from tests.test_api_helpers import AUTH, make_app, make_settings, service, wait_for, write_small_rig

pytestmark = pytest.mark.slow


def test_captured_sequence_is_processed_into_a_skeleton(tmp_path: Path) -> None:
    rig = write_small_rig(tmp_path, n_cameras=8, scale=0.125)
    settings = make_settings(tmp_path, rig=rig)
    app = make_app(tmp_path, processor=create_processor(settings), rig=rig)
    with TestClient(app) as client:
        assert client.get("/healthz").json()["processing_available"] is True
        sid = client.post("/capture", json={"frames": 4}, headers=AUTH).json()["sequence_id"]
        seen: set[str] = set()
        codes: set[int] = set()

        def finished() -> dict[str, object] | None:
            seq = client.get(f"/sequences/{sid}").json()
            seen.add(seq["status"])
            if seq["status"] in ("processing", "captured", "capturing"):
                # 202 until the final stage is stored (it may land just before "done")
                codes.add(client.get(f"/sequences/{sid}/skeleton").status_code)
                return None
            return seq  # type: ignore[no-any-return]

        seq = wait_for(finished, 240, 0.25)
        assert seq["status"] == "done", seq
        assert "processing" in seen and 202 in codes and codes <= {200, 202}
        assert seq["progress"]["frames"] == {"done": 4, "total": 4}
        assert "elapsed" in seq["timings"] and "capture" in seq["timings"]
        response = client.get(f"/sequences/{sid}/skeleton")
        assert response.status_code == 200
        doc = response.json()
        assert doc["stage"] == "final" and len(doc["frames"]) == 4
        truth = json.loads(
            (service(app).store.files.capture_dir(sid) / "ground_truth.json").read_text()
        )
        got = np.array(
            [[p if p is not None else [np.nan] * 3 for p in f["joints"]] for f in doc["frames"]],
            dtype=float,
        )
        want = np.array([f["joints"] for f in truth["frames"]], dtype=float)
        error = np.linalg.norm(got - want, axis=2)
        assert np.isfinite(error).all()
        # measured: median 0.029 m, max 0.091 m (8 cameras at 256x136)
        assert float(np.median(error)) < 0.06, f"median joint error {np.median(error):.3f} m"
        assert float(error.max()) < 0.20, f"largest joint error {error.max():.3f} m"
        mesh = client.get(f"/sequences/{sid}/frames/0/mesh")
        assert mesh.status_code == 200 and mesh.content.startswith(b"ply")
