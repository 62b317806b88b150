"""The Basler pylon backend against the camera emulator in the pypylon wheel.

The emulator is pylon's own GenICam device (node map, transport layer, buffer pool,
trigger logic); nothing of ours is replaced.  It presents PYLON_CAMEMU devices, read at
each enumeration, so the module sets it for its own duration only.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest

from drivers.base import (
    CameraDisconnectedError,
    CameraNotFoundError,
    CameraSettings,
    CameraState,
    CameraTimeoutError,
    IncompatibleStateError,
    Roi,
    TriggerMode,
    UnsupportedFeatureError,
)
from drivers.config import RigConfig, load_rig
from drivers.discovery import DiscoveryOptions, scan_backends
from drivers.genicam.errors import IncompleteFrameError
from drivers.pylon.camera import PylonCamera, PylonOptions, pylon
from drivers.pylon.emulator import ENV_VAR, emulator_serial, simulate_removal
from drivers.registry import RigOptions
from drivers.rig import FrameSet, Rig
from drivers.sim.faults import FaultConfig
from drivers.sim.scene import SimOptions, SimScene
from drivers.trigger.software import SoftwareFanOutTrigger
from stc_service.capture.session import CaptureProgress, run_capture
from stc_service.capture.writer import CaptureWriter
from stc_service.jobs.capture_io import Capture
from stc_service.reconstruction.pipeline import ReconstructionParams, reconstruct_frame
from tests.rigs import small_sim_rig

REPO = Path(__file__).resolve().parent.parent
N_EMULATED = 50
FRAME_WAIT_S = 10.0
"""How long a test waits for a frame it expects: a loaded host (the suite runs a test per
core) can take over a second; the timeouts under test keep their own short waits."""


@pytest.fixture(scope="module", autouse=True)
def pylon_emulator() -> Iterator[None]:
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv(ENV_VAR, str(N_EMULATED))
        yield


def _camera(index: int = 0, **options: object) -> PylonCamera:
    return PylonCamera(
        f"cam{index:02d}",
        emulator_serial(index),
        width=64,
        height=48,
        options=PylonOptions(**options),  # type: ignore[arg-type]
    )


def _pylon_rig(n_cameras: int, width: int = 64, height: int = 48, fps: float = 15.0) -> RigConfig:
    """The first ``n_cameras`` of the sim-50 layout, as emulated Basler cameras."""
    rig = small_sim_rig(n_cameras=N_EMULATED, scale=0.125, fps=fps)
    cameras = []
    for i, cam in enumerate(rig.cameras[:n_cameras]):
        sized = cam.scaled(width / cam.width) if cam.width != width else cam
        cameras.append(
            sized.model_copy(
                update={"backend": "pylon", "serial": emulator_serial(i), "height": height}
            )
        )
    return rig.model_copy(update={"cameras": tuple(cameras), "name": "pylon-emulated"})


def _node(camera: PylonCamera, name: str) -> object:
    return camera.instant_camera.GetNodeMap().GetNode(name).Value


# --- one camera ---------------------------------------------------------------------------
def test_open_finds_camera_by_serial_and_reports_its_trigger_modes() -> None:
    with _camera(3) as cam:
        info = cam.info()
        assert (info.serial, info.model, info.width, info.height) == (
            "0815-0003",
            "Emulation",
            64,
            48,
        )
        assert cam.is_emulated
        # the emulator has Software and Line1 sources but no GigE action-command keys
        assert info.trigger_modes == {
            TriggerMode.FREE_RUN,
            TriggerMode.SOFTWARE,
            TriggerMode.HARDWARE,
        }


def test_unknown_serial_says_what_pylon_sees_and_how_to_get_the_emulator() -> None:
    cam = PylonCamera("ghost", "0815-0999")
    with pytest.raises(CameraNotFoundError) as err:
        cam.open()
    assert "0815-0000" in str(err.value) and "PYLON_CAMEMU" in str(err.value)
    assert cam.state is CameraState.CLOSED


def test_configure_writes_exposure_gain_format_and_roi_to_the_device() -> None:
    with _camera(1) as cam:
        cam.configure(
            CameraSettings(
                exposure_us=2500.0, gain_db=6.0, pixel_format="RGB8", roi=Roi(8, 4, 40, 32)
            )
        )
        assert _node(cam, "ExposureTime") == pytest.approx(2500.0)
        assert _node(cam, "Gain") == pytest.approx(6.0, abs=0.05)
        assert _node(cam, "PixelFormat") == "RGB8Packed"
        assert (_node(cam, "Width"), _node(cam, "Height")) == (40, 32)
        assert (_node(cam, "OffsetX"), _node(cam, "OffsetY")) == (8, 4)
        cam.arm(TriggerMode.SOFTWARE)
        cam.trigger()
        frame = cam.grab(FRAME_WAIT_S)
    assert frame.image.shape == (32, 40, 3) and frame.image.dtype == np.uint8
    assert frame.meta["pixel_format"] == "RGB8Packed"


def test_out_of_range_settings_name_the_device_limits() -> None:
    with _camera(1) as cam:
        with pytest.raises(UnsupportedFeatureError, match=r"Width = 5000 is outside 1\.\.4096"):
            cam.configure(CameraSettings(roi=Roi(0, 0, 5000, 48)))
        with pytest.raises(UnsupportedFeatureError, match="Mono8"):
            cam.configure(CameraSettings(pixel_format="YUV422"))


def test_software_triggers_give_consecutive_device_frame_ids() -> None:
    with _camera(2, trigger_ready_timeout_ms=2000) as cam:
        cam.arm(TriggerMode.SOFTWARE)
        frames = []
        for _ in range(5):
            cam.trigger()
            frames.append(cam.grab(FRAME_WAIT_S))
    assert [f.frame_id for f in frames] == [0, 1, 2, 3, 4]
    assert [f.trigger_index for f in frames] == [0, 1, 2, 3, 4]
    stamps = [f.timestamp_ns for f in frames]
    assert all(b > a for a, b in zip(stamps, stamps[1:], strict=False))
    assert {f.meta["timestamp_source"] for f in frames} == {"host_trigger"}  # no device clock
    # the emulator's test pattern moves by one grey level per frame
    assert int(frames[1].image[0, 0]) - int(frames[0].image[0, 0]) in (1, -255)
    assert cam.frames_grabbed == 5 and cam.frames_dropped == 0


def test_hardware_mode_listens_on_the_input_line_only() -> None:
    with _camera(4, trigger_line="Line2") as cam:
        cam.arm(TriggerMode.HARDWARE)
        assert (_node(cam, "TriggerMode"), _node(cam, "TriggerSource")) == ("On", "Line2")
        with pytest.raises(IncompatibleStateError):
            cam.trigger()
        with pytest.raises(CameraTimeoutError, match="missed trigger"):
            cam.grab(0.05)
        assert cam.frames_dropped == 1


def test_action_mode_on_a_device_without_action_keys_is_unsupported() -> None:
    with _camera(4) as cam, pytest.raises(UnsupportedFeatureError, match="action"):
        cam.arm(TriggerMode.ACTION)


def test_trigger_that_finds_the_device_busy_is_lost() -> None:
    with _camera(5) as cam:
        cam.arm(TriggerMode.SOFTWARE)
        start = time.perf_counter()
        cam.trigger()
        cam.trigger()  # the device needs ~10 ms to produce the first frame
        gap_s = time.perf_counter() - start
        if gap_s > 0.005:
            pytest.skip(f"the host paused {gap_s * 1e3:.1f} ms between the two triggers")
        assert cam.grab(FRAME_WAIT_S).frame_id == 0
        with pytest.raises(CameraTimeoutError):
            cam.grab(0.1)
        cam.trigger()
        assert cam.grab(FRAME_WAIT_S).frame_id == 1  # the lost trigger exposed nothing


def test_frame_lost_in_transfer_is_dropped_and_keeps_its_frame_id() -> None:
    with _camera(6, trigger_ready_timeout_ms=2000) as cam:
        cam.arm(TriggerMode.SOFTWARE)
        cam.trigger()
        assert cam.grab(FRAME_WAIT_S).frame_id == 0
        device = cam.instant_camera
        device.ForceFailedBufferCount.Value = 1
        device.ForceFailedBuffer.Execute()
        cam.trigger()
        with pytest.raises(IncompleteFrameError, match="incomplete"):
            cam.grab(FRAME_WAIT_S)
        device.WaitForFrameTriggerReady(1000, pylon.TimeoutHandling_ThrowException)
        cam.trigger()
        assert cam.grab(FRAME_WAIT_S).frame_id == 2
        assert (cam.frames_grabbed, cam.frames_dropped) == (2, 1)


def test_removed_device_raises_disconnected_and_reopens() -> None:
    cam = _camera(7)
    cam.open()
    try:
        cam.arm(TriggerMode.SOFTWARE)
        simulate_removal(cam)
        with pytest.raises(CameraDisconnectedError, match="removed"):
            cam.grab(0.2)
        assert cam.state is CameraState.DISCONNECTED
        cam.close()
        cam.open()
        cam.arm(TriggerMode.SOFTWARE)
        cam.trigger()
        assert cam.grab(FRAME_WAIT_S).frame_id == 0
    finally:
        cam.close()


def test_emulator_serves_image_files_exactly(tmp_path: Path) -> None:
    rng = np.random.default_rng(7)
    folder = tmp_path / "cam08"
    folder.mkdir()
    images = [rng.integers(0, 256, (48, 64, 3), dtype=np.uint8) for _ in range(3)]
    for i, image in enumerate(images):
        cv2.imwrite(str(folder / f"{i:06d}.png"), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    # each trigger waits for the device: reading the next file the emulator is busy for a
    # while, and on a loaded host a trigger sent meanwhile was lost
    ready = {"trigger_ready_timeout_ms": 2000}
    with _camera(8, image_dir=tmp_path, pixel_format="RGB8", **ready) as cam:
        cam.arm(TriggerMode.SOFTWARE)
        got = []
        for _ in range(4):
            cam.trigger()
            got.append(cam.grab(FRAME_WAIT_S).image)
    for k, image in enumerate(got):
        np.testing.assert_array_equal(image, images[k % 3])  # name order, cycling


def test_image_dir_without_the_camera_folder_says_where_to_put_frames(tmp_path: Path) -> None:
    with pytest.raises(Exception, match="put this camera's frames there"):
        _camera(9, image_dir=tmp_path).open()


# --- the rig --------------------------------------------------------------------------------
def test_fifty_emulated_cameras_two_seconds_at_15_fps_give_complete_synchronized_sets() -> None:
    config = _pylon_rig(N_EMULATED)
    # Frames carry host trigger times (the emulator has no clock), so the spread measures
    # the fan-out loop (~1.6 ms for 50 cameras) plus host scheduling on a shared machine:
    # reported, not asserted; a real rig is triggered by the box or action commands.
    # each software trigger waits for its device (~1 ms each, within the 66 ms period): on a
    # loaded host an emulated device was at times not ready and lost the trigger
    ready = RigOptions(backend_options={"pylon": PylonOptions(trigger_ready_timeout_ms=1000)})
    with Rig.from_config(config, ready, sync_tolerance_ns=100_000_000) as rig:
        sets = list(rig.capture(30, fps=15.0))
        status = rig.status()
    assert len(sets) == 30
    assert all(s.complete and len(s.frames) == N_EMULATED for s in sets)
    assert all(s.frame_ids_agree for s in sets)
    assert not [f for s in sets for f in s.flags if "frame id" in f]
    for k, s in enumerate(sets):
        assert {f.frame_id for f in s.frames.values()} == {k}
    spreads_ms = [s.timestamp_spread_ns / 1e6 for s in sets]
    print(
        f"50-camera software fan-out spread: median {np.median(spreads_ms):.2f} ms, "
        f"max {max(spreads_ms):.2f} ms"
    )
    assert all(st.frames_grabbed == 30 and st.frames_dropped == 0 for st in status)


def test_a_rig_mixing_pylon_and_sim_cameras_collects_both_kinds_every_trigger() -> None:
    # pylon frames are taken on the trigger thread against one deadline (buffered_grab),
    # the simulator's (rendered in grab) on the grab threads: one frame set holds both
    pylon_part = _pylon_rig(3)
    sim_part = small_sim_rig(n_cameras=N_EMULATED, scale=0.03125).cameras[10:13]
    config = pylon_part.model_copy(update={"cameras": pylon_part.cameras + sim_part})
    victim = sim_part[1].id
    faults = FaultConfig(disconnect_at={victim: 2})
    options = RigOptions(backend_options={"sim": SimOptions(seed=2, faults=faults)})
    with Rig.from_config(config, options, sync_tolerance_ns=10**12) as rig:
        kinds = {c.camera_id: c.buffered_grab for c in rig.cameras.values()}
        sets = list(rig.capture(4, fps=15.0))
    assert sum(kinds.values()) == 3 and len(kinds) == 6
    assert [sorted(s.frames) for s in sets] == [sorted(config.camera_ids)] * 2 + [
        sorted(set(config.camera_ids) - {victim})
    ] * 2
    assert [s.missing for s in sets] == [()] * 2 + [(victim,)] * 2
    assert all(f.trigger_index == k for k, s in enumerate(sets) for f in s.frames.values())


class _LossyFanOut(SoftwareFanOutTrigger):
    """A software fan-out whose command to one camera is lost once (a dropped packet)."""

    def __init__(self, camera_id: str, at_index: int) -> None:
        super().__init__()
        self.lost = (camera_id, at_index)

    def _do_fire(self, index: int) -> None:
        keep = self._cameras
        if index == self.lost[1]:
            self._cameras = [c for c in keep if c.camera_id != self.lost[0]]
        try:
            super()._do_fire(index)
        finally:
            self._cameras = keep


def test_removal_missed_trigger_and_lost_frame_are_recorded_and_capture_finishes(
    tmp_path: Path,
) -> None:
    config = _pylon_rig(6)
    ids = config.camera_ids
    removed, missed, dropped = ids[1], ids[3], ids[4]
    # on a starved host (CI: a test per core on two cores) the emulated devices were at
    # times not yet ready when the next software trigger came, lost it, and the test saw
    # an extra fault: each trigger waits for the device here; the faults are injected
    ready = PylonOptions(trigger_ready_timeout_ms=1000)
    cameras = [
        PylonCamera(c.id, c.serial or "", width=c.width, height=c.height, options=ready)
        for c in config.cameras
    ]
    rig = Rig(cameras, _LossyFanOut(missed, at_index=4), config=config, grab_timeout_s=3.0)
    by_id = {c.camera_id: c for c in cameras}

    def inject(progress: CaptureProgress) -> None:
        if progress.frames_done == 3:  # before trigger 3
            simulate_removal(by_id[removed])
        if progress.frames_done == 6:  # trigger 6 reaches the host incomplete
            device = by_id[dropped].instant_camera
            device.ForceFailedBufferCount.Value = 1
            device.ForceFailedBuffer.Execute()

    # 5 fps: a trigger that reaches an emulated camera still busy with the last frame is lost
    # (as on a real camera); on a starved CI host the emulator's threads lagged a 15 fps
    # period and lost one that the test then counted as an extra fault
    writer = CaptureWriter(tmp_path / "cap", config, fps=5.0, frames_planned=10, action="faults")
    with rig:
        summary = run_capture(rig, writer, 10, fps=5.0, on_progress=inject)
        status = {s.id: s for s in rig.status()}
    meta = json.loads((tmp_path / "cap" / "capture.json").read_text())
    frames = meta["frames"]
    assert summary.status == "complete" and summary.frames_written == 10
    assert [removed in f["missing"] for f in frames] == [False] * 3 + [True] * 7
    assert [missed in f["missing"] for f in frames] == [k == 4 for k in range(10)]
    assert [dropped in f["missing"] for f in frames] == [k == 6 for k in range(10)]
    assert meta["missing_views"] == {removed: 7, missed: 1, dropped: 1}
    # the lost trigger left the camera one exposure behind: flagged once, then re-based
    assert [k for k, f in enumerate(frames) if not f["frame_ids_agree"]] == [5]
    assert 5 in meta["flagged_frames"]
    # a frame lost in transfer keeps its id, so the dropping camera stays in step
    assert frames[7]["frame_ids"][dropped] == frames[7]["frame_ids"][ids[0]]
    assert status[removed].state == "disconnected" and "removed" in status[removed].last_error
    assert status[dropped].frames_dropped == 1
    assert status[missed].frames_dropped == 1
    # every complete view was written
    for f in frames:
        folder = tmp_path / "cap" / "frames" / f"{f['index']:06d}"
        assert sorted(p.stem for p in folder.iterdir()) == sorted(set(ids) - set(f["missing"]))


def test_emulator_serving_sim_renders_gives_a_capture_the_replay_backend_reads(
    tmp_path: Path,
) -> None:
    sim_config = small_sim_rig(n_cameras=8, scale=0.0625)
    scene = SimScene(sim_config, SimOptions(seed=2))
    n_frames = 3
    renders = tmp_path / "renders"
    expected = {k: scene.images(k) for k in range(n_frames)}
    for cam in sim_config.camera_ids:
        (renders / cam).mkdir(parents=True)
        for k in range(n_frames):
            cv2.imwrite(
                str(renders / cam / f"{k:06d}.png"),
                cv2.cvtColor(expected[k][cam], cv2.COLOR_RGB2BGR),
            )
    pylon_config = sim_config.model_copy(
        update={
            "cameras": tuple(
                c.model_copy(update={"backend": "pylon", "serial": emulator_serial(10 + i)})
                for i, c in enumerate(sim_config.cameras)
            )
        }
    )
    options = RigOptions(
        backend_options={"pylon": PylonOptions(image_dir=renders, pixel_format="RGB8")}
    )
    out = tmp_path / "cap"
    writer = CaptureWriter(out, pylon_config, fps=15.0, frames_planned=n_frames, action="t")
    with Rig.from_config(pylon_config, options) as rig:
        summary = run_capture(rig, writer, n_frames, fps=15.0)
    assert summary.complete_frame_sets == n_frames

    recorded = load_rig(out / "rig.yaml")
    assert recorded.cameras == pylon_config.cameras
    replay_config = recorded.model_copy(
        update={
            "cameras": tuple(c.model_copy(update={"backend": "replay"}) for c in recorded.cameras)
        }
    )
    replayed: list[FrameSet] = []
    with Rig.from_config(replay_config, RigOptions(replay_dir=out)) as rig:
        replayed = list(rig.capture(n_frames, fps=1000.0))
    for k, frame_set in enumerate(replayed):
        assert frame_set.complete
        for cam, frame in frame_set.frames.items():
            np.testing.assert_array_equal(frame.image, expected[k][cam])

    # with the clean plates of an empty-studio take, the reconstruction reads the capture
    for cam in sim_config.camera_ids:
        plate = cv2.cvtColor(scene.clean_plate(cam), cv2.COLOR_RGB2BGR)
        (out / "background").mkdir(exist_ok=True)
        cv2.imwrite(str(out / "background" / f"{cam}.png"), plate)
    frame = Capture(out).frame(1)
    assert sorted(frame.images) == sorted(sim_config.camera_ids)
    params = frame.params_for(ReconstructionParams(refine=None))
    mesh = reconstruct_frame(frame.images, frame.backgrounds, frame.cameras, params)
    height = float(mesh.vertices[:, 2].max())
    truth = float(scene.ground_truth(1).vertices[:, 2].max())
    assert abs(height - truth) < 0.1  # metres: the actor's height comes back


# --- config, registry, discovery ---------------------------------------------------------
def test_rig_config_cameras_become_pylon_cameras_by_serial() -> None:
    config = _pylon_rig(2)
    with Rig.from_config(config) as rig:
        assert all(isinstance(c, PylonCamera) for c in rig.cameras.values())
        assert [c.info().serial for c in rig.cameras.values()] == ["0815-0000", "0815-0001"]


def test_example_studio_rig_loads() -> None:
    rig = load_rig(REPO / "rig_config" / "studio-50-pylon.example.yaml")
    assert len(rig.cameras) == 50 and {c.backend for c in rig.cameras} == {"pylon"}
    assert len({c.serial for c in rig.cameras}) == 50
    assert rig.trigger.source == "usb"


def test_discovery_lists_the_emulated_cameras() -> None:
    (scan,) = scan_backends(["pylon"], DiscoveryOptions())
    assert scan.error is None
    serials = [d.serial for d in scan.devices]
    assert serials[:3] == ["0815-0000", "0815-0001", "0815-0002"] and len(serials) == N_EMULATED
    assert {d.transport for d in scan.devices} == {"BaslerCamEmu"}
