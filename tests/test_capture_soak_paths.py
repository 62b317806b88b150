"""What the soak's fixes must not lose: every frame set's missing views and sync flags reach
the store though it is updated in batches, and each /events message is encoded once."""

from __future__ import annotations

import json
import tracemalloc
from pathlib import Path

from fastapi.testclient import TestClient

from drivers.recording import FrameRecord, IndexWriter
from drivers.registry import RigOptions
from drivers.sim.faults import FaultConfig
from drivers.sim.scene import SimOptions
from stc_service.api.app import create_app
from stc_service.api.events import Event
from stc_service.jobs.protocol import PendingProcessor
from stc_service.store import SequenceKind, SequenceStatus, SequenceStore, StoredFrameSet
from tests.rigs import small_sim_rig
from tests.test_api_helpers import AUTH, make_settings, wait_for


def test_a_batch_records_what_one_call_per_frame_set_records(tmp_path: Path) -> None:
    data = tmp_path / "data"
    store = SequenceStore.open(f"sqlite:///{data / 'stc.sqlite3'}", data)
    sets = [
        StoredFrameSet(k, ["cam01"] if k % 4 == 1 else [], ["spread"] if k % 3 == 0 else [])
        for k in range(10)
    ]
    one, batched = (
        store.create(kind=SequenceKind.CAPTURE, status=SequenceStatus.CAPTURING, fps=15)
        for _ in range(2)
    )
    for s in sets:
        store.record_frame_set(one.id, s.index, missing=s.missing, flags=s.flags)
    store.record_frame_sets(batched.id, sets[:4])
    store.record_frame_sets(batched.id, [])
    store.record_frame_sets(batched.id, sets[4:])
    a, b = store.get(one.id), store.get(batched.id)
    assert a.frames_captured == b.frames_captured == 10
    assert a.missing_views == b.missing_views == {1: ["cam01"], 5: ["cam01"], 9: ["cam01"]}
    assert a.sync_flags == b.sync_flags == {k: ["spread"] for k in (0, 3, 6, 9)}
    store.close()


def test_a_take_flagged_on_every_frame_set_keeps_every_flag_and_missing_view(
    tmp_path: Path,
) -> None:
    config = small_sim_rig(n_cameras=4, scale=0.0625)
    skewed, victim = config.cameras[0].id, config.cameras[2].id
    faults = FaultConfig(timestamp_skew_ns={skewed: 5_000_000}, disconnect_at={victim: 7})
    options = RigOptions(backend_options={"sim": SimOptions(seed=5, faults=faults)})
    n_frames = 10  # ~0.7 s at the rig's 15 fps: a batch during the take and a last one after
    app = create_app(make_settings(tmp_path), rig_options=options, processor=PendingProcessor())
    with TestClient(app) as client:
        started = client.post("/capture", json={"frames": n_frames}, headers=AUTH)
        assert started.status_code == 202, started.text
        sid = started.json()["sequence_id"]
        seq = wait_for(
            lambda: (r := client.get(f"/sequences/{sid}").json())["status"] != "capturing" and r,
            60,
        )
        pages = [client.get(f"/sequences/{sid}/frame-sets?offset={k}&limit=4") for k in (0, 8)]
        unknown = client.get("/sequences/20260101T000000-abcdef/frame-sets")
        too_long = client.get(f"/sequences/{sid}/frame-sets?limit=100000")
    assert seq["status"] == "captured" and seq["frames_captured"] == n_frames
    assert (seq["frames_flagged"], seq["frames_missing_views"]) == (n_frames, n_frames - 7)
    assert [p.status_code for p in pages] == [200, 200]
    assert [f["frame"] for p in pages for f in p.json()["items"]] == [0, 1, 2, 3, 8, 9]
    assert pages[1].json()["total"] == n_frames
    assert pages[1].json()["items"][0]["missing"] == [victim]
    assert unknown.status_code == 404 and too_long.status_code == 422
    assert [f["frame"] for f in seq["sync_flags"]] == list(range(n_frames))
    assert all(any(skewed in flag for flag in f["flags"]) for f in seq["sync_flags"])
    assert seq["missing_views"] == [{"frame": k, "cameras": [victim]} for k in range(7, n_frames)]


def test_an_event_is_encoded_once_as_server_sent_event_bytes() -> None:
    event = Event(7, "capture", {"phase": "capturing", "done": 3, "fps": float("nan")}, 0.0)
    wire = event.wire
    assert wire is event.wire  # cached: the same bytes go to every client
    lines = wire.decode().split("\n")
    assert lines[0] == "event: capture" and lines[2] == "id: 7" and wire.endswith(b"\n\n")
    assert lines[1].startswith("data: ")
    assert json.loads(lines[1].removeprefix("data: ")) == {
        "phase": "capturing",
        "done": 3,
        "fps": None,  # no NaN in JSON
    }


def test_the_index_keeps_no_per_frame_records_in_memory_during_a_take(tmp_path: Path) -> None:
    cams = [f"cam{i:02d}" for i in range(50)]
    (tmp_path / "frames").mkdir()
    index = IndexWriter(tmp_path, {"fps": 15.0, "cameras": cams})

    def record(k: int) -> FrameRecord:
        return FrameRecord(
            index=k,
            timestamps_ns={c: 10**18 + k * 66_666_667 + 40_000 * i for i, c in enumerate(cams)},
            frame_ids={c: k + 7 for c in cams},
            missing=("cam03",) if k % 100 == 0 else (),
            flags=(f"timestamp spread {k % 9}.1 ms > tolerance 1.000 ms",),
        )

    index.append(record(0))
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    for k in range(1, 400):
        index.append(record(k))
    grown = tracemalloc.get_traced_memory()[0] - before
    tracemalloc.stop()
    # a kept record was ~5 kB (two 50-entry dicts of big ints, the flags): 2 MB here
    assert grown < 100_000, f"{grown / 399:.0f} B per appended frame set"
    summary = index.finish("complete")
    assert summary["frame_count"] == index.frame_count == 400
    assert summary["missing_views"] == {"cam03": 4} and len(summary["flagged_frames"]) == 400
    assert summary["frames"][321] == record(321).to_json()
