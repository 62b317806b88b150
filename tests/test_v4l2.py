"""V4L2: mode negotiation (pure), the ioctl structs (against the kernel ABI), a real device.

The real-device test runs where a /dev/video* capture node exists and is skipped, with
the reason, everywhere else (containers, CI).
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np
import pytest

from drivers.base import CameraNotFoundError, TriggerMode
from drivers.discovery import scan_backends
from drivers.v4l2 import ioctl
from drivers.v4l2.camera import V4l2Camera, resolve_device
from drivers.v4l2.devices import list_v4l2_devices
from drivers.v4l2.negotiation import (
    ModeRequest,
    NegotiationError,
    SizeCaps,
    Span,
    V4l2Mode,
    negotiate,
)

# a typical UVC webcam: raw YUYV up to 30 fps at small sizes, MJPG for the big ones
WEBCAM = [
    SizeCaps("YUYV", Span.single(640), Span.single(480), fps=(5.0, 15.0, 30.0)),
    SizeCaps("YUYV", Span.single(1280), Span.single(720), fps=(5.0, 10.0)),
    SizeCaps("MJPG", Span.single(640), Span.single(480), fps=(15.0, 30.0, 60.0)),
    SizeCaps("MJPG", Span.single(1280), Span.single(720), fps=(15.0, 30.0)),
    SizeCaps("H264", Span.single(1920), Span.single(1080), fps=(30.0,)),
]


# --- negotiation ----------------------------------------------------------------------
def test_uncompressed_format_wins_when_it_reaches_the_rate() -> None:
    assert negotiate(WEBCAM, ModeRequest(640, 480, 30.0)) == V4l2Mode("YUYV", 640, 480, 30.0)


def test_lowest_sufficient_rate_is_chosen() -> None:
    assert negotiate(WEBCAM, ModeRequest(640, 480, 12.0)).fps == 15.0


def test_compressed_format_only_when_raw_is_too_slow() -> None:
    assert negotiate(WEBCAM, ModeRequest(1280, 720, 25.0)) == V4l2Mode("MJPG", 1280, 720, 30.0)


def test_format_preference_is_the_callers() -> None:
    mode = negotiate(WEBCAM, ModeRequest(640, 480, 30.0, formats=("MJPG", "YUYV")))
    assert mode.fourcc == "MJPG"


def test_too_fast_a_request_says_the_best_rate_at_that_size() -> None:
    with pytest.raises(NegotiationError, match="1280x720 at most at 30 fps"):
        negotiate(WEBCAM, ModeRequest(1280, 720, 50.0))


def test_a_size_the_device_lacks_lists_what_it_offers() -> None:
    with pytest.raises(NegotiationError) as err:
        negotiate(WEBCAM, ModeRequest(2048, 1088, 30.0))
    message = str(err.value)
    assert "no 2048x1088 mode" in message and "640x480, 1280x720" in message
    assert "H264" in message  # listed among its formats, though not usable


def test_stepwise_sizes_and_continuous_rates() -> None:
    industrial = [SizeCaps("GREY", Span(64, 2048, 16), Span(64, 1088, 2), fps_range=(1.0, 90.0))]
    assert negotiate(industrial, ModeRequest(1024, 544, 30.0)) == V4l2Mode("GREY", 1024, 544, 30.0)
    with pytest.raises(NegotiationError, match="no 1000x544"):
        negotiate(industrial, ModeRequest(1000, 544, 30.0))  # off the 16-pixel step
    with pytest.raises(NegotiationError, match="at most at 90 fps"):
        negotiate(industrial, ModeRequest(1024, 544, 120.0))


# --- the ioctl ABI ----------------------------------------------------------------------
def test_ioctl_numbers_and_struct_sizes_match_videodev2_h() -> None:
    assert ioctl.VIDIOC_QUERYCAP == 0x80685600
    assert ioctl.VIDIOC_ENUM_FMT == 0xC0405602
    assert ioctl.VIDIOC_ENUM_FRAMESIZES == 0xC02C564A
    assert ioctl.VIDIOC_ENUM_FRAMEINTERVALS == 0xC034564B
    assert ioctl.fourcc_to_str(ioctl.str_to_fourcc("YUYV")) == "YUYV"
    assert ioctl.str_to_fourcc("GREY") == 0x59455247  # v4l2_fourcc('G','R','E','Y')


def test_answers_unpack_as_the_kernel_fills_them() -> None:
    grey = ioctl.str_to_fourcc("GREY")
    discrete = struct.pack("=III6I8x", 0, grey, 1, 1280, 720, 0, 0, 0, 0)
    assert ioctl.unpack_frame_size(discrete) == (Span.single(1280), Span.single(720))
    stepwise = struct.pack("=III6I8x", 0, grey, 3, 64, 2048, 16, 64, 1088, 2)
    assert ioctl.unpack_frame_size(stepwise) == (Span(64, 2048, 16), Span(64, 1088, 2))
    interval = struct.pack("=IIIII6I8x", 0, grey, 640, 480, 1, 1, 30, 0, 0, 0, 0)
    assert ioctl.unpack_frame_interval(interval) == (30.0,)
    ranged = struct.pack("=IIIII6I8x", 0, grey, 640, 480, 2, 1, 90, 1, 1, 1, 1000)
    assert ioctl.unpack_frame_interval(ranged) == (1.0, 90.0, "range")
    caps = struct.pack(
        "=16s32s32sIII12x",
        b"uvcvideo",
        b"HD Webcam",
        b"usb-0000:00:14.0-1",
        0x050F00,
        0x84A00001,
        0x04200001,
    )
    cap = ioctl.unpack_capability(caps)
    assert (cap.driver, cap.card, cap.bus_info) == ("uvcvideo", "HD Webcam", "usb-0000:00:14.0-1")
    assert cap.can_capture and cap.capabilities == 0x04200001  # the node's own caps


def test_missing_device_is_not_found_with_a_hint(tmp_path: Path) -> None:
    cam = V4l2Camera("web", str(tmp_path / "video99"), width=640, height=480, fps=30.0)
    with pytest.raises(CameraNotFoundError, match="stc rig list"):
        cam.open()
    with pytest.raises(FileNotFoundError):
        resolve_device("no-such-camera-serial")


def test_listing_without_devices_is_empty_not_an_error(tmp_path: Path) -> None:
    assert list_v4l2_devices(dev=tmp_path) == []
    (scan,) = scan_backends(["v4l2"])
    assert scan.error is None


# --- a real device ---------------------------------------------------------------------
def _first_capture_device() -> str | None:
    devices = list_v4l2_devices()
    return devices[0].name.split(" ")[0] if devices and devices[0].accessible else None


@pytest.mark.skipif(
    _first_capture_device() is None,
    reason="no accessible V4L2 capture device (/dev/video*) on this machine",
)
def test_real_device_negotiates_and_streams_with_driver_timestamps() -> None:
    path = _first_capture_device()
    assert path is not None
    fd = ioctl.open_device(Path(path))
    try:
        modes = ioctl.enumerate_modes(fd)
    finally:
        os.close(fd)
    assert modes, "a capture device lists at least one mode"
    first = modes[0]
    fps = min(first.fps) if first.fps else (first.fps_range or (5.0, 5.0))[0]
    cam = V4l2Camera("real", path, width=first.width.minimum, height=first.height.minimum, fps=fps)
    with cam:
        assert cam.info().trigger_modes == {TriggerMode.FREE_RUN}
        cam.arm(TriggerMode.FREE_RUN)
        frames = [cam.grab(2.0) for _ in range(3)]
    assert [f.frame_id for f in frames] == [0, 1, 2]
    assert all(isinstance(f.image, np.ndarray) and f.image.dtype == np.uint8 for f in frames)
    stamps = [f.timestamp_ns for f in frames]
    assert stamps == sorted(stamps)
