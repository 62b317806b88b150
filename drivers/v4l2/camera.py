"""Video4Linux2 cameras (USB webcams, capture cards) through OpenCV's V4L2 capture.

The mode (pixel format, size, frame rate) is negotiated from what the device lists
(:mod:`drivers.v4l2.ioctl`, :func:`drivers.v4l2.negotiation.negotiate`) and then set
through OpenCV.  V4L2 devices free-run: no software or hardware trigger, so a V4L2
camera belongs in a rig only for previews and tests, never in a synchronized capture.

Timestamps are the driver's buffer timestamps (``CAP_PROP_POS_MSEC``: the kernel's
``CLOCK_MONOTONIC`` at capture, as OpenCV's V4L2 backend reports it); frame ids count
the frames read since arm.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from drivers.base import (
    Camera,
    CameraDisconnectedError,
    CameraError,
    CameraInfo,
    CameraNotFoundError,
    CameraSettings,
    CameraTimeoutError,
    Frame,
    TriggerMode,
    UnsupportedFeatureError,
)
from drivers.config import CameraConfig, RigConfig
from drivers.registry import RigOptions, register_backend
from drivers.v4l2 import ioctl
from drivers.v4l2.negotiation import (
    PREFERRED_FORMATS,
    ModeRequest,
    NegotiationError,
    V4l2Mode,
    negotiate,
)

BY_ID = Path("/dev/v4l/by-id")


@dataclass(frozen=True)
class V4l2Options:
    """Backend options (``RigOptions.backend_options["v4l2"]``).

    fps : frame rate to negotiate (None: the rig's trigger.fps)
    formats : acceptable pixel formats, most preferred first
    """

    fps: float | None = None
    formats: tuple[str, ...] = PREFERRED_FORMATS


def resolve_device(serial: str) -> Path:
    """The device node for a rig config's ``serial``.

    A path (``/dev/video0``, ``/dev/v4l/by-id/usb-...-video-index0``) is used as is;
    anything else is matched against the names in ``/dev/v4l/by-id`` (they carry the USB
    serial number, so they survive re-plugging, unlike ``/dev/videoN``).
    """
    if serial.startswith("/"):
        return Path(serial)
    if BY_ID.is_dir():
        matches = sorted(p for p in BY_ID.iterdir() if serial in p.name and "index0" in p.name)
        if matches:
            return matches[0]
    raise FileNotFoundError(serial)


class V4l2Camera(Camera):
    backend = "v4l2"

    def __init__(
        self,
        camera_id: str,
        serial: str,
        *,
        width: int,
        height: int,
        fps: float,
        options: V4l2Options | None = None,
    ) -> None:
        super().__init__(camera_id)
        self.serial = serial
        self.options = options or V4l2Options()
        self.request = ModeRequest(width, height, self.options.fps or fps, self.options.formats)
        self.mode: V4l2Mode | None = None
        self._capture: Any = None
        self._path: Path | None = None
        self._frames = 0
        self._exposure_us: float | None = None
        self._info = CameraInfo(
            camera_id,
            self.backend,
            serial=serial,
            width=width,
            height=height,
            trigger_modes=frozenset({TriggerMode.FREE_RUN}),
        )

    def info(self) -> CameraInfo:
        return self._info

    def _do_open(self) -> None:
        try:
            path = resolve_device(self.serial)
            fd = ioctl.open_device(path)
        except FileNotFoundError:
            raise CameraNotFoundError(
                self.camera_id,
                f"no V4L2 device {self.serial}; 'stc rig list' shows the /dev/video* nodes "
                "and their /dev/v4l/by-id names",
            ) from None
        except PermissionError:
            raise CameraError(
                self.camera_id,
                f"permission denied on {self.serial}: add your user to the 'video' group "
                "(sudo usermod -aG video $USER) and log in again",
            ) from None
        try:
            capability = ioctl.query_capability(fd)
            if not capability.can_capture:
                raise UnsupportedFeatureError(
                    self.camera_id,
                    f"{path} ({capability.card}) is not a capture device; "
                    "pick the camera's first node (index0)",
                )
            try:
                self.mode = negotiate(ioctl.enumerate_modes(fd), self.request)
            except NegotiationError as exc:
                raise UnsupportedFeatureError(self.camera_id, str(exc)) from None
        finally:
            os.close(fd)
        self._path = path
        self._info = CameraInfo(
            self.camera_id,
            self.backend,
            model=capability.card,
            serial=self.serial,
            width=self.mode.width,
            height=self.mode.height,
            trigger_modes=frozenset({TriggerMode.FREE_RUN}),
        )

    def _do_configure(self, settings: CameraSettings) -> None:
        if settings.roi is not None or settings.pixel_format is not None:
            raise UnsupportedFeatureError(
                self.camera_id,
                "a V4L2 camera's size and format come from negotiation with "
                "the rig config's width, height and fps, not from configure()",
            )
        if settings.gain_db is not None:
            raise UnsupportedFeatureError(self.camera_id, "V4L2 has no gain in dB")
        self._exposure_us = settings.exposure_us

    def _do_arm(self, mode: TriggerMode) -> None:
        assert self.mode is not None and self._path is not None
        capture = cv2.VideoCapture(str(self._path), cv2.CAP_V4L2)
        if not capture.isOpened():
            raise CameraError(self.camera_id, f"OpenCV cannot open {self._path} with V4L2")
        capture.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter.fourcc(*self.mode.fourcc.ljust(4)))
        capture.set(cv2.CAP_PROP_FRAME_WIDTH, self.mode.width)
        capture.set(cv2.CAP_PROP_FRAME_HEIGHT, self.mode.height)
        capture.set(cv2.CAP_PROP_FPS, self.mode.fps)
        capture.set(cv2.CAP_PROP_BUFFERSIZE, 4)
        exposure = self._exposure_us
        if exposure is not None:  # V4L2 absolute exposure is in 100 us units
            capture.set(cv2.CAP_PROP_AUTO_EXPOSURE, 1)
            capture.set(cv2.CAP_PROP_EXPOSURE, exposure / 100.0)
        got = (
            int(capture.get(cv2.CAP_PROP_FRAME_WIDTH)),
            int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT)),
        )
        if got != (self.mode.width, self.mode.height):
            capture.release()
            raise UnsupportedFeatureError(
                self.camera_id,
                f"the driver set {got[0]}x{got[1]} instead of the negotiated "
                f"{self.mode.width}x{self.mode.height}",
            )
        self._capture = capture
        self._frames = 0

    def _do_grab(self, timeout_s: float) -> Frame:
        assert self._path is not None
        self._capture.set(cv2.CAP_PROP_READ_TIMEOUT_MSEC, max(1.0, timeout_s * 1000))
        ok, bgr = self._capture.read()
        if not ok or bgr is None:
            if not self._path.exists():
                raise CameraDisconnectedError(
                    self.camera_id,
                    f"{self._path} disappeared (unplugged?); plug it in and reopen the camera",
                )
            raise CameraTimeoutError(self.camera_id, f"no frame within {timeout_s:.3g} s")
        stamp_ms = float(self._capture.get(cv2.CAP_PROP_POS_MSEC))
        source = "driver" if stamp_ms > 0 else "host_arrival"
        stamp = round(stamp_ms * 1e6) if stamp_ms > 0 else time.time_ns()
        image: np.ndarray = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB) if bgr.ndim == 3 else bgr
        frame = Frame(
            image=image,
            camera_id=self.camera_id,
            frame_id=self._frames,
            trigger_index=self._frames,
            timestamp_ns=stamp,
            meta={
                "timestamp_source": source,
                "pixel_format": self.mode.fourcc if self.mode else "",
            },
        )
        self._frames += 1
        return frame

    def _do_disarm(self) -> None:
        if self._capture is not None:
            self._capture.release()
            self._capture = None

    def _do_close(self) -> None:
        self._do_disarm()


def _factory(config: CameraConfig, rig: RigConfig, options: RigOptions) -> Camera:
    v4l2_options = options.for_backend("v4l2", V4l2Options())
    if not config.serial:
        raise CameraNotFoundError(
            config.id, "a V4L2 camera needs serial: /dev/videoN or a /dev/v4l/by-id name"
        )
    return V4l2Camera(
        config.id,
        config.serial,
        width=config.width,
        height=config.height,
        fps=rig.trigger.fps,
        options=v4l2_options,
    )


register_backend("v4l2", _factory)
