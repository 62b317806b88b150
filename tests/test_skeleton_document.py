"""One skeleton document: the frames a stage flagged survive every path (file, API, export)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from stc_service.export.formats import export_sequence
from stc_service.export.skeleton_json import read_skeleton, write_skeleton
from stc_service.jobs.events import JobEvent
from stc_service.skeleton.document import SkeletonDocument
from stc_service.skeleton.sequence import SkeletonFormatError, SkeletonSequence
from stc_service.store import SequenceKind, SequenceStatus
from tests.test_api_helpers import make_app, service

PROBLEMS = ((2, "reconstruct: empty_frame_set: no views"), (5, "views missing: cam01"))


def _sequence(seed: int, n_frames: int = 8) -> SkeletonSequence:
    rng = np.random.default_rng(seed)
    joints = rng.normal(0.0, 0.3, (n_frames, 20, 3)) + (0.0, 0.0, 1.0)
    joints[2] = np.nan  # the rejected frame has no joints
    confidence = np.where(np.isfinite(joints[..., 0]), rng.uniform(0.2, 1.0, (n_frames, 20)), 0)
    return SkeletonSequence.from_arrays(
        joints, 30.0, "final", confidence, np.arange(10, 10 + n_frames), PROBLEMS
    )


@pytest.fixture
def app(tmp_path: Path) -> FastAPI:
    return make_app(tmp_path)


def test_get_skeleton_keeps_the_problems_the_queue_reported(app: FastAPI) -> None:
    sequence = _sequence(seed=3)
    with TestClient(app) as client:
        state = service(app)
        sid = state.store.create(
            kind=SequenceKind.CAPTURE, status=SequenceStatus.PROCESSING, fps=30.0
        ).id
        # what the worker queue reports, through the service's one hand-off to the store
        state.pipeline.on_event(JobEvent("skeleton", sid, stage="final", skeleton=sequence))
        state.pipeline.on_event(JobEvent("sequence_done", sid))
        response = client.get(f"/sequences/{sid}/skeleton")
        assert response.status_code == 200, response.text
        doc = response.json()
        schema = client.get("/openapi.json").json()["components"]["schemas"]
    assert doc["problems"] == [{"index": k, "reason": r} for k, r in PROBLEMS]
    served = SkeletonSequence.from_dict(doc)
    assert served.problems == PROBLEMS
    assert np.array_equal(np.isnan(served.joints), np.isnan(sequence.joints))
    assert np.nanmax(np.abs(served.joints - sequence.joints)) < 1e-6
    assert "problems" in schema["SkeletonDocument"]["properties"]


def test_the_file_the_cli_writes_and_the_json_export_keep_problems(tmp_path: Path) -> None:
    sequence = _sequence(seed=4)
    write_skeleton(tmp_path / "s.json", sequence)
    assert read_skeleton(tmp_path / "s.json").problems == PROBLEMS
    exported = json.loads(export_sequence(sequence, "json"))
    assert SkeletonDocument.model_validate(exported).problems[1].reason == PROBLEMS[1][1]
    # the array form and the pydantic model are one schema: the document validates as both
    assert SkeletonSequence.from_document(sequence.to_document()).problems == PROBLEMS


def test_one_validator_names_what_is_wrong() -> None:
    doc = _sequence(seed=5).to_dict()
    doc["frames"][1]["joints"] = doc["frames"][1]["joints"][:19]
    with pytest.raises(SkeletonFormatError, match=r"frames\.1\.joints"):
        SkeletonSequence.from_dict(doc)
    doc = _sequence(seed=5).to_dict()
    doc["problems"] = [{"index": 1}]
    with pytest.raises(SkeletonFormatError, match=r"problems\.0\.reason"):
        SkeletonSequence.from_dict(doc)
