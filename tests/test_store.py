"""The store: rows and files, status life cycle, atomic files, restart recovery."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError
from sqlalchemy import event

from drivers.recording import complete_frames
from stc_service.skeleton.joints import JOINT_NAMES, N_JOINTS
from stc_service.store import (
    SequenceKind,
    SequenceNotFoundError,
    SequenceStatus,
    SequenceStore,
    SkeletonDocument,
    atomic_write_bytes,
)
from stc_service.store.files import InvalidIdentifierError
from stc_service.store.repository import LISTED_FRAME_SETS, StoredFrameSet


def _store(tmp_path: Path) -> SequenceStore:
    data = tmp_path / "data"
    return SequenceStore.open(f"sqlite:///{data / 'stc.sqlite3'}", data)


def _document(n_frames: int, rng: np.random.Generator, stage: str = "final") -> SkeletonDocument:
    joints = rng.normal(0.0, 0.3, (n_frames, N_JOINTS, 3)) + [0.0, 0.0, 1.0]
    frames = [
        {"index": k, "t": k / 30, "joints": joints[k].tolist(), "confidence": [1.0] * N_JOINTS}
        for k in range(n_frames)
    ]
    frames[1]["joints"][7] = None  # a joint that was not found
    return SkeletonDocument.model_validate({"fps": 30.0, "stage": stage, "frames": frames})


def test_create_update_and_read_back(tmp_path: Path) -> None:
    store = _store(tmp_path)
    rec = store.create(
        kind=SequenceKind.CAPTURE,
        status=SequenceStatus.CAPTURING,
        fps=30,
        frames_planned=5,
        action="arm-stretch",
        notes="take 1",
    )
    for k in range(5):
        store.record_frame_set(
            rec.id,
            k,
            missing=["cam03"] if k == 2 else [],
            flags=["timestamp spread 3.1 ms > 1.0 ms"] if k == 4 else [],
        )
    store.set_progress(rec.id, "initial", 3, 5)
    store.set_timing(rec.id, "capture", 1.25)
    store.add_frame_error(rec.id, 3, "initial", "no silhouette in 2 views")
    store.set_status(rec.id, SequenceStatus.CAPTURED)
    got = store.get(rec.id)
    assert got.status is SequenceStatus.CAPTURED and got.frames_captured == 5
    assert got.missing_views == {2: ["cam03"]}
    assert got.sync_flags == {4: ["timestamp spread 3.1 ms > 1.0 ms"]}
    assert got.progress == {"initial": {"done": 3, "total": 5}}
    assert got.timings == {"capture": 1.25}
    assert [(e.frame, e.stage) for e in got.frame_errors] == [(3, "initial")]
    assert got.created_at.tzinfo is not None and got.updated_at >= got.created_at
    store.close()
    # a second store on the same files sees the same rows (a service restart)
    again = _store(tmp_path).get(rec.id)
    assert again == got


def test_list_pages_newest_first_and_filters(tmp_path: Path) -> None:
    store = _store(tmp_path)
    ids = [
        store.create(kind=SequenceKind.CAPTURE, status=SequenceStatus.CAPTURED, fps=30).id
        for _ in range(7)
    ]
    store.set_status(ids[0], SequenceStatus.FAILED, "disk full")
    page, total = store.list(offset=0, limit=3)
    assert total == 7 and len(page) == 3
    everything = store.list(limit=50)[0]
    assert [r.created_at for r in everything] == sorted(
        (r.created_at for r in everything), reverse=True
    )
    assert {r.id for r in everything} == set(ids)
    failed, n_failed = store.list(status=SequenceStatus.FAILED)
    assert n_failed == 1 and failed[0].id == ids[0] and failed[0].message == "disk full"
    second_page = store.list(offset=3, limit=3)[0]
    assert not {r.id for r in page} & {r.id for r in second_page}


def test_unknown_and_malformed_ids_are_not_found(tmp_path: Path) -> None:
    store = _store(tmp_path)
    with pytest.raises(SequenceNotFoundError):
        store.get("20260101T000000-abcdef")
    with pytest.raises(SequenceNotFoundError):
        store.get("../../etc/passwd")
    with pytest.raises(InvalidIdentifierError):
        store.files.sequence_dir("../outside")


def test_skeleton_round_trip_and_csv(tmp_path: Path) -> None:
    store = _store(tmp_path)
    rec = store.create(kind=SequenceKind.CAPTURE, status=SequenceStatus.PROCESSING, fps=30)
    doc = _document(4, np.random.default_rng(3))
    path = store.save_skeleton(rec.id, doc)
    assert path.parent.parent == store.files.sequence_dir(rec.id)
    assert store.get(rec.id).skeleton_stages == ("final",)
    loaded = SkeletonDocument.model_validate_json(path.read_bytes())
    # the one skeleton writer keeps coordinates to the micrometre
    assert loaded.model_dump(exclude={"frames"}) == doc.model_dump(exclude={"frames"})
    for got, want in zip(loaded.frames, doc.frames, strict=True):
        assert got.index == want.index and got.t == pytest.approx(want.t, abs=1e-6)
        assert [p is None for p in got.joints] == [p is None for p in want.joints]
        for p, q in zip(got.joints, want.joints, strict=True):
            assert p is None or q is None or np.allclose(p, q, atol=1e-6)


def test_skeleton_documents_are_validated(tmp_path: Path) -> None:
    good = _document(2, np.random.default_rng(0)).model_dump()
    bad_names = {**good, "joint_names": list(reversed(JOINT_NAMES))}
    with pytest.raises(ValidationError):
        SkeletonDocument.model_validate(bad_names)
    short = json.loads(json.dumps(good))
    short["frames"][0]["joints"] = short["frames"][0]["joints"][:19]
    with pytest.raises(ValidationError):
        SkeletonDocument.model_validate(short)


def test_delete_removes_files_keeps_a_tombstone(tmp_path: Path) -> None:
    store = _store(tmp_path)
    rec = store.create(kind=SequenceKind.CAPTURE, status=SequenceStatus.CAPTURED, fps=30)
    store.save_skeleton(rec.id, _document(2, np.random.default_rng(1)))
    folder = store.files.sequence_dir(rec.id)
    assert folder.is_dir()
    store.delete(rec.id)
    assert not folder.exists()
    assert store.get(rec.id).status is SequenceStatus.DELETED
    assert store.list()[1] == 0 and store.list(status=SequenceStatus.DELETED)[1] == 1
    assert not any(store.files.tmp_root.iterdir())


def test_recovery_marks_capturing_interrupted_and_requeues_processing(tmp_path: Path) -> None:
    store = _store(tmp_path)
    capturing = store.create(
        kind=SequenceKind.CAPTURE, status=SequenceStatus.CAPTURING, fps=30, frames_planned=10
    )
    frames = store.files.capture_dir(capturing.id) / "frames"
    for k in range(3):  # three complete frame sets and one the writer had not renamed yet
        (frames / f"{k:06d}").mkdir(parents=True)
        (frames / f"{k:06d}" / "cam00.png").write_bytes(b"\x89PNG")
    (frames / ".staging-000003").mkdir()
    processing = store.create(kind=SequenceKind.CAPTURE, status=SequenceStatus.PROCESSING, fps=30)
    done = store.create(kind=SequenceKind.CAPTURE, status=SequenceStatus.DONE, fps=30)
    (store.files.tmp_root / "import-leftover").mkdir()
    store.close()

    store = _store(tmp_path)
    report = store.recover_after_restart()
    assert report.interrupted == (capturing.id,)
    assert report.to_process == (processing.id,)
    rec = store.get(capturing.id)
    assert rec.status is SequenceStatus.INTERRUPTED and rec.frames_captured == 3
    assert "3 complete frame sets" in rec.message
    assert complete_frames(store.files.capture_dir(capturing.id)) == [0, 1, 2]
    assert store.get(done.id).status is SequenceStatus.DONE
    assert not any(store.files.tmp_root.iterdir())


def test_atomic_write_leaves_old_or_new_content(tmp_path: Path) -> None:
    target = tmp_path / "file.json"
    atomic_write_bytes(target, b"old" * 1000)
    seen: set[bytes] = set()
    stop = threading.Event()

    def reader() -> None:
        while not stop.is_set():
            seen.add(target.read_bytes())

    thread = threading.Thread(target=reader)
    thread.start()
    for i in range(200):
        atomic_write_bytes(target, (b"new" if i % 2 else b"old") * 1000)
    stop.set()
    thread.join()
    assert seen <= {b"old" * 1000, b"new" * 1000}
    assert [p.name for p in tmp_path.iterdir()] == ["file.json"]


def test_concurrent_frame_set_records_are_all_counted(tmp_path: Path) -> None:
    store = _store(tmp_path)
    rec = store.create(kind=SequenceKind.CAPTURE, status=SequenceStatus.CAPTURING, fps=30)

    def record(start: int) -> None:
        for k in range(start, start + 25):
            store.record_frame_set(rec.id, k, missing=[f"cam{k % 3}"] if k % 5 == 0 else [])

    threads = [threading.Thread(target=record, args=(25 * i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    got = store.get(rec.id)
    assert got.frames_captured == 100
    assert sorted(got.missing_views) == list(range(0, 100, 5))


def test_a_long_flagged_take_costs_the_same_per_frame_set_and_lists_a_page(
    tmp_path: Path,
) -> None:
    """Every set of a 1,500-set take is flagged (a software trigger's spread) and every
    third misses a view: the bytes sent to the database per batch stay flat, the record
    lists the first sets and counts them all, and the rest are paged."""
    store = _store(tmp_path)
    sid = store.create(kind=SequenceKind.CAPTURE, status=SequenceStatus.CAPTURING, fps=15).id
    sent: list[int] = []

    def count(
        _conn: object, _cursor: object, statement: str, parameters: object, *_: object
    ) -> None:
        sent[-1] += len(statement) + len(repr(parameters))

    event.listen(store.engine, "before_cursor_execute", count)
    try:
        n_sets, batch = 1500, 10
        for start in range(0, n_sets, batch):
            sent.append(0)
            store.record_frame_sets(
                sid,
                [
                    StoredFrameSet(k, ["cam07"] if k % 3 == 0 else [], [f"spread {k} ms"])
                    for k in range(start, start + batch)
                ],
            )
    finally:
        event.remove(store.engine, "before_cursor_execute", count)
    first, last = np.mean(sent[1:11]), np.mean(sent[-10:])
    assert last < 1.1 * first, (first, last)

    record = store.get(sid)
    assert (record.frames_captured, record.frames_flagged, record.frames_missing_views) == (
        n_sets,
        n_sets,
        n_sets // 3,
    )
    assert list(record.sync_flags) == list(range(LISTED_FRAME_SETS))
    assert list(record.missing_views) == list(range(0, 3 * LISTED_FRAME_SETS, 3))
    page, total = store.problem_frame_sets(sid, offset=1400, limit=200)
    assert total == n_sets and [p.frame for p in page] == list(range(1400, n_sets))
    assert page[1].missing == ["cam07"] and page[1].flags == ["spread 1401 ms"]
    assert store.missing_cameras(sid, 1401) == ["cam07"] and store.missing_cameras(sid, 1402) == []

    store.delete(sid)
    assert store.problem_frame_sets(sid)[1] == 0
    store.close()
