"""The Rig over simulated cameras: synchronized frame sets, faults recorded and survived."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.base import CameraState, IncompatibleStateError, TriggerMode
from drivers.registry import RigOptions
from drivers.rig import Rig
from drivers.sim.faults import FaultConfig
from drivers.sim.scene import SimOptions
from tests.rigs import small_sim_rig


def _rig(faults: FaultConfig | None = None, n_cameras: int = 4, seed: int = 0) -> Rig:
    config = small_sim_rig(n_cameras=n_cameras, scale=0.0625)
    sim = SimOptions(seed=seed, faults=faults or FaultConfig())
    options = RigOptions(backend_options={"sim": sim})
    return Rig.from_config(config, options)


def test_clean_capture_gives_complete_synchronized_frame_sets() -> None:
    with _rig() as rig:
        sets = list(rig.capture(3, fps=30))
    assert [s.trigger_index for s in sets] == [0, 1, 2]
    for s in sets:
        assert s.complete and s.frame_ids_agree and not s.flags
        assert s.timestamp_spread_ns == 0
        assert len(s.frames) == 4
        for frame in s.frames.values():
            assert frame.image.dtype == np.uint8 and frame.image.shape == (68, 128, 3)
            assert frame.trigger_index == s.trigger_index
    # consecutive triggers are one period apart on the device clock
    first = [next(iter(s.frames.values())).timestamp_ns for s in sets]
    assert np.abs(np.diff(first) - 1e9 / 30).max() <= 1


def test_disconnect_marks_camera_missing_and_capture_goes_on() -> None:
    config = small_sim_rig(n_cameras=4, scale=0.0625)
    victim = config.cameras[1].id
    faults = FaultConfig(disconnect_at={victim: 2})
    options = RigOptions(backend_options={"sim": SimOptions(faults=faults)})
    with Rig.from_config(config, options) as rig:
        sets = list(rig.capture(4, fps=30))
        assert rig.cameras[victim].state is CameraState.DISCONNECTED
        status = {s.id: s for s in rig.status()}
    assert [victim in s.missing for s in sets] == [False, False, True, True]
    assert all(len(s.frames) == 3 for s in sets[2:])
    assert status[victim].last_error is not None and "disconnect" in status[victim].last_error


def test_drops_and_skew_are_flagged() -> None:
    config = small_sim_rig(n_cameras=4, scale=0.0625)
    skewed = config.cameras[0].id
    faults = FaultConfig(drop_rate=0.3, timestamp_skew_ns={skewed: 5_000_000})
    options = RigOptions(backend_options={"sim": SimOptions(seed=3, faults=faults)})
    with Rig.from_config(config, options) as rig:
        sets = list(rig.capture(8, fps=30))
        status = {c.id: c for c in rig.status()}
    n_missing = sum(len(s.missing) for s in sets)
    assert 0 < n_missing < 8 * 4
    spread_flagged = [s for s in sets if skewed in s.frames and len(s.frames) > 2]
    assert spread_flagged and all(
        s.timestamp_spread_ns >= 5_000_000 and any(f"median: {skewed}" in f for f in s.flags)
        for s in spread_flagged
    )
    # the rig status names the skewed camera, not the others
    assert status[skewed].sync_flags >= len(spread_flagged)
    # (with only two views there is no majority: both are off the median)
    pairs = sum(1 for s in sets if skewed in s.frames and len(s.frames) == 2)
    assert all(c.sync_flags <= pairs for cam, c in status.items() if cam != skewed)


def test_missed_trigger_puts_frame_ids_out_of_step() -> None:
    faults = FaultConfig(missed_trigger_rate=0.25)
    with _rig(faults, seed=5) as rig:
        sets = list(rig.capture(10, fps=30))
    assert any(s.missing for s in sets)
    assert any(not s.frame_ids_agree for s in sets)


def test_same_seed_gives_identical_images() -> None:
    with _rig(seed=11) as a, _rig(seed=11) as b:
        sa, sb = next(a.capture(1)), next(b.capture(1))
    for cam in sa.frames:
        assert np.array_equal(sa.frames[cam].image, sb.frames[cam].image)


def test_software_trigger_on_free_running_camera_is_refused() -> None:
    with _rig(n_cameras=1) as rig:
        cam = next(iter(rig.cameras.values()))
        cam.arm(TriggerMode.FREE_RUN)
        with pytest.raises(IncompatibleStateError, match="arm\\(TriggerMode.SOFTWARE\\)"):
            cam.trigger()
        frame = cam.grab()
        assert frame.image.ndim == 3
        cam.disarm()


def test_close_releases_the_grab_threads_and_the_rig_reopens() -> None:
    import threading

    def grab_threads() -> int:
        return sum(1 for t in threading.enumerate() if t.name.startswith("rig-grab"))

    before = grab_threads()
    rig = _rig(n_cameras=2)
    with rig:
        assert len(list(rig.capture(1, fps=30))) == 1
        assert grab_threads() > before
    assert grab_threads() == before
    with rig:  # closed is not finished: a second take starts new threads
        assert list(rig.capture(1, fps=30))[0].complete
    assert grab_threads() == before


def test_prepare_take_sets_the_simulated_motion_without_reopening() -> None:
    rig = _rig(n_cameras=2)
    with rig:
        cameras = dict(rig.cameras)
        stretch = rig.ground_truth(20)
        rig.prepare_take("squat")
        squat = rig.ground_truth(20)
        rig.prepare_take("arm-stretch")
        again = rig.ground_truth(20)
        assert rig.cameras == cameras and all(c.state is CameraState.OPEN for c in cameras.values())
        assert list(rig.capture(1, fps=30))[0].complete  # the same, still open, rig records
    assert stretch is not None and squat is not None and again is not None
    moved = np.linalg.norm(squat.joints - stretch.joints, axis=1).max()
    assert moved > 0.05, f"another action moved the joints by only {moved:.3f} m"
    assert np.allclose(again.joints, stretch.joints)


def test_prepare_take_is_refused_while_armed() -> None:
    with _rig(n_cameras=2) as rig:
        camera = next(iter(rig.cameras.values()))
        camera.arm(TriggerMode.SOFTWARE)
        with pytest.raises(IncompatibleStateError, match="prepare a take"):
            camera.prepare_take("squat")
