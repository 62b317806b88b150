"""One name per fact: a store row, its record and the API's models use the same field
names, and the models are built from the record (``model_validate(..., from_attributes)``)."""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path

import numpy as np
from sqlalchemy import text

from drivers.rig import CameraStatus
from stc_service.api.schemas import CameraOut, SequenceDetail, SequenceSummary
from stc_service.skeleton.sequence import SkeletonSequence
from stc_service.store import SequenceKind, SequenceRecord, SequenceStatus, SequenceStore
from stc_service.store.models import SequenceRow


def test_a_store_row_reaches_the_api_model_with_every_field(tmp_path: Path) -> None:
    store = SequenceStore.open(f"sqlite:///{tmp_path / 'stc.db'}", tmp_path / "data")
    try:
        kind, status = SequenceKind.CAPTURE, SequenceStatus.CAPTURING
        sid = store.create(
            kind=kind, status=status, fps=12.5, frames_planned=9, action="jump", notes="take 3"
        ).id
        store.record_frame_set(sid, 2, missing=["c01", "c07"], flags=["spread 3.1 ms"])
        store.record_frame_set(sid, 0)
        store.set_progress(sid, "frames", 1, 2)
        store.set_timing(sid, "elapsed", 1.5)
        store.add_frame_error(sid, 2, "reconstruct", "hull_collapsed: 2 views")
        joints = np.random.default_rng(4).normal(size=(2, 20, 3))
        store.save_skeleton(sid, SkeletonSequence.from_arrays(joints, 12.5, "final"))
        store.set_status(sid, SequenceStatus.PROCESSING, "queued for processing")
        record = store.get(sid)
        with store.engine.connect() as connection:  # the columns keep their names
            stored = connection.execute(
                text("SELECT n_frames_planned, n_frames_captured FROM sequences")
            ).one()
            error_frame = connection.execute(text("SELECT frame_index FROM frame_errors")).one()
    finally:
        store.close()

    names = {f.name for f in fields(SequenceRecord)}
    assert set(SequenceDetail.model_fields) == names  # the record's names, all of them
    per_frame = {"frame_errors", "missing_views", "sync_flags"}  # rows of their own tables
    assert names - per_frame <= set(SequenceRow.__mapper__.column_attrs.keys())
    assert tuple(stored) == (9, 2) and tuple(error_frame) == (2,)

    detail = SequenceDetail.model_validate(record, from_attributes=True).model_dump(mode="json")
    assert detail == {
        "id": sid,
        "kind": "capture",
        "status": "processing",
        "action": "jump",
        "fps": 12.5,
        "frames_planned": 9,
        "frames_captured": 2,
        "created_at": detail["created_at"],
        "updated_at": detail["updated_at"],
        "skeleton_stages": ["final"],
        "notes": "take 3",
        "message": "queued for processing",
        "progress": {"frames": {"done": 1, "total": 2}},
        "timings": {"elapsed": 1.5},
        "frames_missing_views": 1,
        "frames_flagged": 1,
        "missing_views": [{"frame": 2, "cameras": ["c01", "c07"]}],
        "sync_flags": [{"frame": 2, "flags": ["spread 3.1 ms"]}],
        "frame_errors": [
            {"frame": 2, "stage": "reconstruct", "message": "hull_collapsed: 2 views"}
        ],
        "process_attempts": 1,
    }
    assert SequenceDetail.model_validate(detail).created_at == record.created_at
    assert record.updated_at >= record.created_at
    summary = SequenceSummary.model_validate(record, from_attributes=True).model_dump(mode="json")
    assert summary == {k: detail[k] for k in SequenceSummary.model_fields}


def test_a_camera_status_reaches_the_api_model_with_every_field() -> None:
    named = {"id": "cam07", "backend": "sim", "model": "sim-camera", "serial": "SIM-0007"}
    counts = {"width": 128, "height": 68, "frames_grabbed": 40, "frames_dropped": 2}
    now = {"state": "armed", "fps": 15.0, "last_frame_ns": 123_456_789, "sync_flags": 3}
    status = CameraStatus.model_validate({**named, **counts, **now, "last_error": "missed"})
    assert set(CameraStatus.model_fields) == {*named, *counts, *now, "last_error"}
    out = CameraOut.model_validate(status, from_attributes=True).model_dump()
    thumbnail = "/rig/cameras/cam07/thumbnail"
    assert out == {**status.model_dump(), "last_frame_at": None, "thumbnail_url": thumbnail}
