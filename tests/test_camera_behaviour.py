"""One behaviour suite, run on every backend that works without hardware.

sim (the rendered synthetic studio), pylon-emulator (pypylon's camera emulator) and
gentl-sim (the viky.cti GenTL producer, free-running only).  Each backend is a
:class:`Harness`: how to make a camera, a settings change it accepts, the trigger mode it
syncs with, and how to make one frame arrive.  The tests are the contract every backend
keeps (the ``drivers.base.Camera`` state machine and its errors); hardware-only variants
are at the end, behind the ``hardware`` marker.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
import pytest

from drivers.base import (
    Camera,
    CameraSettings,
    CameraState,
    CameraTimeoutError,
    Frame,
    IncompatibleStateError,
    Roi,
    TriggerMode,
    UnsupportedFeatureError,
)
from drivers.genicam.camera import GenTLCamera, GenTLOptions
from drivers.genicam.producer import bundled_simulator_cti
from drivers.pylon.camera import PylonCamera, PylonOptions
from drivers.pylon.emulator import ENV_VAR, emulator_serial
from drivers.registry import RigOptions, create_camera
from drivers.sim.scene import SimOptions
from tests.rigs import small_sim_rig


@dataclass(frozen=True)
class Harness:
    name: str
    make: Callable[[], Camera]
    mode: TriggerMode
    settings: CameraSettings
    shape: tuple[int, ...]
    """Image shape after ``settings``."""
    timeout_s: float
    """A grab timeout shorter than the time to the next frame (after a trigger-less wait)."""

    def deliver(self, camera: Camera, timeout_s: float = 2.0) -> Frame:
        if self.mode is TriggerMode.SOFTWARE:
            camera.trigger()
        return camera.grab(timeout_s)

    def start(self, camera: Camera) -> Frame:
        """Open the camera, arm it in this mode and take its first frame."""
        camera.open()
        camera.arm(self.mode)
        return self.deliver(camera)


def _sim() -> Camera:
    rig = small_sim_rig(n_cameras=2, scale=0.0625)
    return create_camera(rig.cameras[0], rig, RigOptions(backend_options={"sim": SimOptions()}))


def _pylon() -> Camera:
    # a trigger waits for the emulated device (a loaded host left it unready at times)
    ready = PylonOptions(trigger_ready_timeout_ms=2000)
    return PylonCamera("emu", emulator_serial(20), width=64, height=48, options=ready)


def _gentl() -> Camera:
    options = GenTLOptions(cti=bundled_simulator_cti(), free_run_fps=4.0)
    return GenTLCamera("viky", "0", width=128, height=100, options=options)


HARNESSES = [
    Harness(
        "sim", _sim, TriggerMode.SOFTWARE, CameraSettings(exposure_us=2000.0), (68, 128, 3), 0.05
    ),
    Harness(
        "pylon-emulator",
        _pylon,
        TriggerMode.SOFTWARE,
        CameraSettings(exposure_us=2000.0, roi=Roi(0, 0, 48, 32)),
        (32, 48),
        0.05,
    ),
    # free-running at 4 fps: a grab right after a frame waits ~250 ms for the next one
    Harness(
        "gentl-sim",
        _gentl,
        TriggerMode.FREE_RUN,
        CameraSettings(pixel_format="Mono8", roi=Roi(0, 0, 144, 112)),
        (112, 144),
        0.05,
    ),
]


@pytest.fixture(scope="module", autouse=True)
def pylon_emulator() -> Iterator[None]:
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv(ENV_VAR, "32")
        yield


@pytest.fixture(params=HARNESSES, ids=[h.name for h in HARNESSES])
def harness(request: pytest.FixtureRequest) -> Harness:
    return request.param  # type: ignore[no-any-return]


@pytest.fixture
def camera(harness: Harness) -> Iterator[Camera]:
    cam = harness.make()
    yield cam
    cam.close()


def test_open_reports_the_device(harness: Harness, camera: Camera) -> None:
    camera.open()
    assert camera.state is CameraState.OPEN
    info = camera.info()
    assert info.camera_id == camera.camera_id and info.backend == camera.backend
    assert info.serial and info.width > 0 and info.height > 0
    assert harness.mode in info.trigger_modes
    with pytest.raises(IncompatibleStateError, match="cannot open while open"):
        camera.open()


def test_grab_and_trigger_need_an_armed_camera(harness: Harness, camera: Camera) -> None:
    camera.open()
    with pytest.raises(IncompatibleStateError, match="must be armed"):
        camera.grab(0.1)
    with pytest.raises(IncompatibleStateError, match="must be armed"):
        camera.trigger()


def test_configured_frames_have_the_configured_shape(harness: Harness, camera: Camera) -> None:
    camera.open()
    camera.configure(harness.settings)
    assert camera.settings == harness.settings
    camera.arm(harness.mode)
    assert camera.state is CameraState.ARMED and camera.trigger_mode is harness.mode
    frame = harness.deliver(camera)
    assert frame.camera_id == camera.camera_id
    assert frame.image.shape == harness.shape and frame.image.dtype == np.uint8
    assert frame.image.flags.writeable  # the frame owns its pixels
    assert camera.frames_grabbed == 1 and camera.last_frame_ns == frame.timestamp_ns


def test_frame_ids_count_up_one_per_frame(harness: Harness, camera: Camera) -> None:
    camera.open()
    camera.arm(harness.mode)
    frames = [harness.deliver(camera) for _ in range(3)]
    ids = [f.frame_id for f in frames]
    assert ids == list(range(ids[0], ids[0] + 3))
    stamps = [f.timestamp_ns for f in frames]
    assert stamps == sorted(stamps) and len(set(stamps)) == 3


def test_timeout_is_counted_and_the_camera_goes_on(harness: Harness, camera: Camera) -> None:
    harness.start(camera)
    with pytest.raises(CameraTimeoutError):
        camera.grab(harness.timeout_s)
    assert camera.state is CameraState.ARMED and camera.frames_dropped == 1
    assert harness.deliver(camera).image.size > 0


def test_unsupported_trigger_mode_is_refused_clearly(harness: Harness, camera: Camera) -> None:
    camera.open()
    assert TriggerMode.ACTION not in camera.info().trigger_modes  # no GigE action keys here
    with pytest.raises(UnsupportedFeatureError, match="'action' is not supported; supported:"):
        camera.arm(TriggerMode.ACTION)
    assert camera.state is CameraState.OPEN


def test_close_from_armed_then_reopen_delivers_again(harness: Harness, camera: Camera) -> None:
    harness.start(camera)
    camera.close()
    assert camera.state is CameraState.CLOSED
    camera.close()  # closing twice is harmless
    with camera:
        camera.arm(harness.mode)
        assert harness.deliver(camera).image.size > 0
    assert camera.state is CameraState.CLOSED


def test_disarm_returns_to_open_and_rearm_works(harness: Harness, camera: Camera) -> None:
    harness.start(camera)
    camera.disarm()
    assert camera.state is CameraState.OPEN and camera.trigger_mode is None
    camera.arm(harness.mode)
    assert harness.deliver(camera).image.size > 0


# --- real hardware (skipped unless the device is named) ------------------------------------
@pytest.mark.hardware
@pytest.mark.skipif(
    not os.environ.get("STC_TEST_PYLON_SERIAL"),
    reason="set STC_TEST_PYLON_SERIAL to a connected Basler camera's serial",
)
def test_real_basler_camera_software_and_hardware_trigger() -> None:
    cam = PylonCamera("real", os.environ["STC_TEST_PYLON_SERIAL"])
    with cam:
        assert cam.info().model != "Emulation"
        cam.configure(CameraSettings(exposure_us=2000.0))
        cam.arm(TriggerMode.SOFTWARE)
        frames = []
        for _ in range(3):
            cam.trigger()
            frames.append(cam.grab(2.0))
        assert {f.meta["timestamp_source"] for f in frames} == {"device"}
        ids = [f.frame_id for f in frames]
        assert ids == list(range(ids[0], ids[0] + 3))
        cam.disarm()
        cam.arm(TriggerMode.HARDWARE)
        with pytest.raises(CameraTimeoutError):  # no trigger box pulses
            cam.grab(0.2)


@pytest.mark.hardware
@pytest.mark.skipif(
    not (os.environ.get("STC_GENTL_CTI") and os.environ.get("STC_TEST_GENTL_SERIAL")),
    reason="set STC_GENTL_CTI and STC_TEST_GENTL_SERIAL for a connected GenTL camera",
)
def test_real_gentl_camera_software_trigger() -> None:
    cam = GenTLCamera("real", os.environ["STC_TEST_GENTL_SERIAL"])
    with cam:
        cam.arm(TriggerMode.SOFTWARE)
        frames = []
        for _ in range(3):
            cam.trigger()
            frames.append(cam.grab(2.0))
    ids = [f.frame_id for f in frames]
    assert ids == list(range(ids[0], ids[0] + 3))
