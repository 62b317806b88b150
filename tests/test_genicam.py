"""The GenTL backend (harvesters) against the simulator producer in the genicam wheel, and
the pixel-format decoding shared with the pylon backend.

``viky.cti`` is a real GenTL producer: three virtual "Viky" cameras, 400x400 RGBa8 or
Mono8, free-running only, no exposure, gain or trigger features.
"""

from __future__ import annotations

import importlib
import re
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from drivers.base import (
    CameraNotFoundError,
    CameraSettings,
    CameraTimeoutError,
    IncompatibleStateError,
    Roi,
    TriggerMode,
    UnsupportedFeatureError,
)
from drivers.config import load_rig
from drivers.discovery import DiscoveryOptions, scan_backends
from drivers.genicam.camera import GenTLCamera, GenTLOptions
from drivers.genicam.pixels import PixelFormatError, decode, device_pixel_format
from drivers.genicam.producer import (
    ProducerNotConfiguredError,
    bundled_simulator_cti,
    resolve_producers,
)
from drivers.registry import RigOptions, create_camera
from drivers.rig import Rig
from drivers.trigger.action import ActionKeys

REPO = Path(__file__).resolve().parent.parent
CTI = bundled_simulator_cti()


def _camera(serial: str = "0", **options: object) -> GenTLCamera:
    return GenTLCamera(
        f"viky{serial}",
        serial,
        width=128,
        height=100,
        options=GenTLOptions(cti=CTI, **options),  # type: ignore[arg-type]
    )


# --- pixel formats ----------------------------------------------------------------------
def test_bayer_patterns_decode_to_the_right_colours() -> None:
    """A pure red scene under each GenICam Bayer layout must come out red."""
    red = np.zeros((8, 8), np.uint8)
    offsets = {"BayerRG8": (0, 0), "BayerGR8": (0, 1), "BayerGB8": (1, 0), "BayerBG8": (1, 1)}
    for name, (row, col) in offsets.items():
        mosaic = red.copy()
        mosaic[row::2, col::2] = 200  # the red sites of this layout
        rgb = decode(mosaic.reshape(-1), 8, 8, name)
        assert rgb.shape == (8, 8, 3)
        assert tuple(rgb[4, 4]) == (200, 0, 0), name


def test_packed_formats_decode_in_one_copy_that_owns_its_memory() -> None:
    rng = np.random.default_rng(3)
    rgb = rng.integers(0, 256, (5, 7, 3), dtype=np.uint8)
    alpha = rng.integers(0, 256, (5, 7, 1), dtype=np.uint8)
    cases = {
        "RGB8": rgb,
        "RGB8Packed": rgb,
        "BGR8": rgb[..., ::-1],
        "RGBa8": np.concatenate([rgb, alpha], axis=2),
        "BGRA8Packed": np.concatenate([rgb[..., ::-1], alpha], axis=2),
    }
    for name, raw in cases.items():
        buffer = np.ascontiguousarray(raw).reshape(-1)
        out = decode(buffer, 7, 5, name)
        np.testing.assert_array_equal(out, rgb, err_msg=name)
        assert out.flags.owndata or out.base is None or not np.shares_memory(out, buffer), name
    mono = rng.integers(0, 256, (5, 7), dtype=np.uint8)
    out = decode(mono.reshape(-1), 7, 5, "Mono8")
    np.testing.assert_array_equal(out, mono)
    assert not np.shares_memory(out, mono)


def test_unknown_or_short_buffers_are_refused() -> None:
    with pytest.raises(PixelFormatError, match="Mono8"):
        decode(np.zeros(16, np.uint8), 4, 4, "YUV422_8")
    with pytest.raises(PixelFormatError, match="too small"):
        decode(np.zeros(15, np.uint8), 4, 4, "Mono8")
    assert device_pixel_format("RGB8", ("Mono8", "RGB8Packed")) == "RGB8Packed"
    assert device_pixel_format("RGB8Packed", ("RGB8",)) == "RGB8"


# --- the simulator producer --------------------------------------------------------------
def test_open_finds_the_device_and_sets_the_rig_size() -> None:
    with _camera("1") as cam:
        info = cam.info()
        assert (info.model, info.serial, info.width, info.height) == ("Viky", "1", 128, 100)
        assert info.trigger_modes == {TriggerMode.FREE_RUN}
        assert cam.node_map.get_node("Width").value == 128


def test_features_the_device_lacks_give_clear_errors() -> None:
    with _camera() as cam:
        with pytest.raises(UnsupportedFeatureError, match="Viky has no ExposureTime feature"):
            cam.configure(CameraSettings(exposure_us=1000.0))
        with pytest.raises(UnsupportedFeatureError, match="Viky has no Gain feature"):
            cam.configure(CameraSettings(gain_db=3.0))
        with pytest.raises(UnsupportedFeatureError, match="OffsetX"):
            cam.configure(CameraSettings(roi=Roi(10, 0, 128, 100)))
        with pytest.raises(UnsupportedFeatureError, match="Width = 50 is outside 100..800"):
            cam.configure(CameraSettings(roi=Roi(0, 0, 50, 100)))
        for mode in (TriggerMode.SOFTWARE, TriggerMode.HARDWARE, TriggerMode.ACTION):
            with pytest.raises(UnsupportedFeatureError, match="supported: free_run"):
                cam.arm(mode)


def test_free_run_frames_decode_and_count_up() -> None:
    with _camera("2", free_run_fps=100.0) as cam:
        cam.configure(CameraSettings(pixel_format="Mono8", roi=Roi(0, 0, 160, 120)))
        cam.arm(TriggerMode.FREE_RUN)
        assert cam.node_map.get_node("AcquisitionFrameRate").value == pytest.approx(100.0)
        frames = [cam.grab(1.0) for _ in range(4)]
        with pytest.raises(IncompatibleStateError, match="free_run"):
            cam.trigger()
    ids = [f.frame_id for f in frames]
    assert ids == list(range(ids[0], ids[0] + 4))
    assert all(f.image.shape == (120, 160) and f.image.dtype == np.uint8 for f in frames)
    assert {f.meta["timestamp_source"] for f in frames} == {"host_arrival"}  # no device clock
    assert frames[0].meta["pixel_format"] == "Mono8"


def test_rgba_frames_arrive_as_rgb_and_follow_the_ball() -> None:
    with _camera("0", free_run_fps=50.0) as cam:
        cam.arm(TriggerMode.FREE_RUN)
        first, second = cam.grab(1.0), cam.grab(1.0)
    assert first.image.shape == (100, 128, 3)
    assert not np.array_equal(first.image, second.image)  # the simulator's ball moves


def test_grab_times_out_when_the_device_is_slower_than_the_timeout() -> None:
    with _camera("1", free_run_fps=2.0) as cam:
        cam.arm(TriggerMode.FREE_RUN)
        cam.grab(1.5)
        start = time.monotonic()
        with pytest.raises(CameraTimeoutError, match="no frame within 0.05 s"):
            cam.grab(0.05)
        assert time.monotonic() - start < 0.4
        assert cam.frames_dropped == 1


def test_reopen_after_close_delivers_again() -> None:
    cam = _camera("0", free_run_fps=50.0)
    for _ in range(2):
        cam.open()
        cam.arm(TriggerMode.FREE_RUN)
        assert cam.grab(1.0).image.shape == (100, 128, 3)
        cam.close()


def test_unknown_serial_lists_what_the_producer_sees() -> None:
    with pytest.raises(CameraNotFoundError, match=r"no GenTL device with serial 9.*0 \(Viky\)"):
        _camera("9").open()


def test_producer_comes_from_the_setting(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("STC_GENTL_CTI", raising=False)
    with pytest.raises(ProducerNotConfiguredError, match="set STC_GENTL_CTI"):
        resolve_producers(None)
    monkeypatch.setenv("STC_GENTL_CTI", f"{CTI}")
    assert resolve_producers(None) == (CTI,)
    with GenTLCamera("viky", "2", width=128, height=100) as cam:  # no cti option
        assert cam.info().model == "Viky"
    monkeypatch.setenv("STC_GENTL_CTI", "/nowhere/Producer.cti")
    with pytest.raises(ProducerNotConfiguredError, match="does not exist"):
        resolve_producers(None)


def test_software_triggered_rig_over_free_running_cameras_explains_why_none_armed() -> None:
    config = load_rig(REPO / "rig_config" / "studio-50-genicam.example.yaml")
    cameras = tuple(
        c.model_copy(update={"serial": str(i), "width": 128, "height": 100})
        for i, c in enumerate(config.cameras[:2])
    )
    small = config.model_copy(
        update={
            "cameras": cameras,
            "trigger": config.trigger.model_copy(update={"source": "software"}),
        }
    )
    options = RigOptions(backend_options={"genicam": GenTLOptions(cti=CTI)})
    with (
        Rig.from_config(small, options) as rig,
        pytest.raises(Exception, match="supported: free_run"),
    ):
        next(rig.capture(1))


def test_example_studio_rig_loads() -> None:
    rig = load_rig(REPO / "rig_config" / "studio-50-genicam.example.yaml")
    assert len(rig.cameras) == 50 and {c.backend for c in rig.cameras} == {"genicam"}
    assert rig.trigger.source == "action" and rig.trigger.device is not None


def test_discovery_lists_the_simulators_devices() -> None:
    (scan,) = scan_backends(["genicam"], DiscoveryOptions(gentl_cti=(CTI,)))
    assert scan.error is None
    assert [(d.serial, d.model) for d in scan.devices] == [
        ("0", "Viky"),
        ("1", "Viky"),
        ("2", "Viky"),
    ]
    assert all(isinstance(d.name, str) and d.name for d in scan.devices)


def test_decoding_matches_opencv_for_a_written_image(tmp_path: Path) -> None:
    """The decoder's RGB is the same image OpenCV reads back from disk as RGB."""
    rng = np.random.default_rng(5)
    rgb = rng.integers(0, 256, (6, 9, 3), dtype=np.uint8)
    cv2.imwrite(str(tmp_path / "x.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    bgr = cv2.imread(str(tmp_path / "x.png"))
    np.testing.assert_array_equal(decode(bgr.reshape(-1), 9, 6, "BGR8"), rgb)


def test_the_factory_takes_the_rig_s_action_keys_and_refuses_what_it_cannot_use() -> None:
    example = load_rig(REPO / "rig_config" / "studio-50-genicam.example.yaml")
    trigger = example.trigger.model_copy(
        update={"source": "action", "device": "5:7:0xff@10.0.0.255"}
    )
    rig = example.model_copy(update={"trigger": trigger})
    config = rig.cameras[0].model_copy(update={"serial": "0"})
    camera = create_camera(
        config, rig, RigOptions(backend_options={"genicam": GenTLOptions(cti=CTI)})
    )
    assert isinstance(camera, GenTLCamera) and camera.serial == "0"
    assert camera.options.cti == CTI
    assert camera.options.action_keys == ActionKeys(5, 7, 0xFF)

    with pytest.raises(CameraNotFoundError, match="GenTL camera needs its serial number"):
        create_camera(config.model_copy(update={"serial": ""}), rig, RigOptions())
    with pytest.raises(TypeError, match=r"backend_options\['genicam'\] must be a ") as info:
        create_camera(config, rig, RigOptions(backend_options={"genicam": str(CTI)}))
    named = re.search(r"must be a ([\w.]+)", str(info.value))
    assert named is not None  # the message names a class that imports
    module, _, name = named.group(1).rpartition(".")
    assert getattr(importlib.import_module(module), name) is GenTLOptions
