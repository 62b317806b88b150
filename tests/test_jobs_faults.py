"""Bad frames on the real per-frame task: each is recorded with its reason, the others finish.

One capture of six frame sets on a small simulated rig, given one fault per frame:
0 clean, 1 a camera's transfer arrives as garbage (``FaultConfig.corrupt``), 2 a damaged
image file, 3 an empty frame set, 4 the actor half outside the capture volume, 5 clean.
Bad views are checked strictly here (``on_bad_view="fail"``), so frames 1 and 2 fail; by
default they are dropped and recorded (tests/test_security_views.py).
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from drivers.sim.faults import FaultConfig
from stc_service.export.skeleton_json import read_skeleton
from stc_service.jobs.cluster import ClusterConfig
from stc_service.jobs.events import JobEvent
from stc_service.jobs.queue import JobSummary, WorkerQueue
from stc_service.skeleton.sequence import SkeletonSequence
from tests.test_jobs_helpers import (
    FAST,
    empty_frame_set,
    record_capture,
    shift_person,
    small_rig,
    truncate_image,
)

STRICT = replace(FAST, reconstruction=replace(FAST.reconstruction, on_bad_view="fail"))


@pytest.fixture(scope="module")
def faulty_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, JobSummary, list[JobEvent]]:
    root = tmp_path_factory.mktemp("faults")
    capture = root / "capture"
    rig = small_rig(n_cameras=8, scale=0.125)
    garbled, damaged = rig.cameras[3].id, rig.cameras[5].id
    record_capture(capture, 6, rig, FaultConfig(corrupt=((garbled, 1),)))
    truncate_image(capture, 2, damaged)
    empty_frame_set(capture, 3)
    shift_person(capture, 4, rig, (1.0, 0.0, 0.0))  # volume x in [-1, 1]: half out on +x
    events: list[JobEvent] = []
    with WorkerQueue(ClusterConfig(workers=2)) as queue:
        summary = queue.process_capture(capture, root / "out", events.append, params=STRICT)
    return capture, summary, events


def test_each_fault_is_a_recorded_frame_error_and_the_rest_finish(faulty_run) -> None:
    capture, summary, events = faulty_run
    by_index = {o.index: o for o in summary.outcomes}
    assert sorted(by_index) == list(range(6)) and len(summary.outcomes) == 6

    damaged = by_index[2]
    assert not damaged.ok and damaged.error.startswith("corrupted_image:")
    assert "not a decodable image" in damaged.error
    empty = by_index[3]
    assert not empty.ok and empty.error.startswith("empty_frame_set:")
    outside = by_index[4]
    assert not outside.ok and outside.error.startswith("outside_volume:")
    assert "+x" in outside.error

    truth = read_skeleton(capture / "ground_truth.json")
    for k in (0, 5):
        assert by_index[k].ok, by_index[k].error
        error = np.nanmean(np.linalg.norm(by_index[k].joints_array() - truth.joints[k], axis=1))
        assert error < 0.15, f"frame {k}: {error:.3f} m from the truth"  # 8 views, coarse hull
    errors = {(e.frame, e.stage) for e in events if e.kind == "frame_error"}
    assert {frame for frame, _ in errors} >= {2, 3, 4}

    # recorded on disk with the reasons, and the sequence went on without those frames
    stored = json.loads((summary.out_dir / "frames" / "000003.json").read_text())
    assert stored["ok"] is False and stored["error"] == empty.error
    assert sorted(p.name for p in (summary.out_dir / "meshes").iterdir()) == [
        f"{k:06d}.ply" for k, o in sorted(by_index.items()) if o.ok
    ]
    final = SkeletonSequence.from_dict(
        json.loads((summary.out_dir / "skeleton_final.json").read_text())
    )
    assert summary.ok and final.n_frames == 6 and np.isfinite(final.joints).all()
    problems = dict(final.problems)
    assert problems[3] == f"reconstruct: {empty.error}"
    assert problems[2] == f"read: {damaged.error}"


def test_a_garbled_transfer_is_recorded(faulty_run) -> None:
    _, summary, _ = faulty_run
    garbled = summary.outcomes[1]
    assert not garbled.ok and garbled.error.startswith("corrupted_image:")
    assert "pixel noise" in garbled.error
