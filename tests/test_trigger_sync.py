"""Sync checks per frame set, and the software fan-out trigger over simulated cameras."""

from __future__ import annotations

import numpy as np

from drivers.base import CameraState, Frame, TriggerMode
from drivers.registry import RigOptions, create_camera
from drivers.sim.scene import SimOptions
from drivers.trigger.software import SoftwareFanOutTrigger
from drivers.trigger.sync import check_sync
from tests.rigs import small_sim_rig


def _frame(camera_id: str, frame_id: int, timestamp_ns: int) -> Frame:
    return Frame(np.zeros((2, 2), np.uint8), camera_id, frame_id, frame_id, timestamp_ns)


def test_spread_is_max_minus_min_and_flagged_over_tolerance() -> None:
    frames = {
        "a": _frame("a", 5, 1_000_000_000),
        "b": _frame("b", 5, 1_000_400_000),
        "c": _frame("c", 5, 1_002_500_000),
    }
    ok = check_sync(frames, tolerance_ns=3_000_000)
    assert (ok.spread_ns, ok.frame_ids_agree, ok.flags) == (2_500_000, True, ())
    late = check_sync(frames, tolerance_ns=1_000_000)
    assert late.spread_ns == 2_500_000
    assert late.flags == ("timestamp spread 2.500 ms > tolerance 1.000 ms (off the median: c)",)
    assert late.off_step == ("c",)


def test_frame_ids_are_checked_against_each_cameras_expected_id() -> None:
    frames = {"a": _frame("a", 10, 0), "b": _frame("b", 9, 0), "c": _frame("c", 3, 0)}
    # cameras count from their own origin; only the step since the last set matters
    report = check_sync(frames, 1_000_000, expected_frame_ids={"a": 10, "b": 10, "c": 3})
    assert not report.frame_ids_agree
    assert report.flags == ("frame id out of step: b",)
    assert check_sync(frames, 1_000_000, {"a": 10, "c": 3}).frame_ids_agree


def test_a_single_or_no_frame_has_no_spread() -> None:
    assert check_sync({"a": _frame("a", 0, 123)}, 0).spread_ns == 0
    assert check_sync({}, 0).spread_ns == 0


def test_software_fan_out_triggers_every_armed_camera_and_records_refusals() -> None:
    rig = small_sim_rig(n_cameras=3, scale=0.0625)
    options = RigOptions(backend_options={"sim": SimOptions()})
    cameras = [create_camera(c, rig, options) for c in rig.cameras]
    for cam in cameras:
        cam.open()
    cameras[0].arm(TriggerMode.SOFTWARE)
    cameras[1].arm(TriggerMode.FREE_RUN)  # refuses software triggers
    cameras[2].arm(TriggerMode.SOFTWARE)
    trigger = SoftwareFanOutTrigger()
    trigger.arm(cameras)
    assert [trigger.fire(), trigger.fire()] == [0, 1]
    assert [cameras[0].grab(0.1).trigger_index, cameras[0].grab(0.1).trigger_index] == [0, 1]
    assert cameras[2].grab(0.1).trigger_index == 0
    assert trigger.failures == {cameras[1].camera_id: 2}
    assert "arm(TriggerMode.SOFTWARE) first" in trigger.last_error[cameras[1].camera_id]
    cameras[2].close()  # a closed camera is skipped, not an error
    trigger.fire()
    assert cameras[2].state is CameraState.CLOSED and cameras[2].camera_id not in trigger.failures
    for cam in cameras:
        cam.close()
