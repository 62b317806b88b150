"""Basler cameras through pypylon (GigE, USB3 and pylon's camera emulator).

Per camera one pylon ``InstantCamera`` found by serial number.  Frames come through
pylon's own buffer pool (``MaxNumBuffer`` buffers, ``GrabStrategy_OneByOne``): each
result's buffer is read in place (``GetArrayZeroCopy``), decoded into the frame's image
in one copy, and handed back to the pool at once.

Frame ids are the device's block ids (one per exposure, also for a frame lost in
transfer), timestamps the device's (converted to ns).  A device without a clock (the
emulator) gets the host time of the software trigger that exposed the frame, or the
arrival time otherwise; ``Frame.meta["timestamp_source"]`` says which.

Removal (cable pulled, power lost) is reported by pylon's device-removal callback; the
next ``grab`` or ``trigger`` raises :class:`CameraDisconnectedError`.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from drivers.base import (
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
from drivers.genicam.device import SerialNumberCamera, trigger_modes
from drivers.genicam.errors import IncompleteFrameError
from drivers.genicam.pixels import PixelFormatError, decode
from drivers.pylon import devices
from drivers.pylon.emulator import DEVICE_CLASS as EMULATOR_CLASS
from drivers.registry import register_backend
from drivers.trigger.action import ActionKeys

pylon, genicam = devices.import_pypylon()

_TRIGGER_SOURCES = {TriggerMode.SOFTWARE: "Software", TriggerMode.ACTION: "Action1"}


@dataclass(frozen=True)
class PylonOptions:
    """Backend options (``RigOptions.backend_options["pylon"]``).

    emulated_cameras : > 0 makes pylon's emulator present that many devices
                       (serials 0815-0000 ...); for tests and demos without hardware
    image_dir : emulator only: camera ``<id>`` serves the image files of
                ``image_dir/<id>/`` in name order (e.g. renders of the simulated rig)
    buffer_count : pylon buffers per camera (frames in flight before the pool runs dry)
    pixel_format : set on open (the rig YAML has none); None leaves the device's
    trigger_line : input line wired to the trigger box for HARDWARE mode
    action_keys : keys written to the camera for ACTION mode (a rig config with
                  ``trigger.source: action`` overrides them with its ``trigger.device``)
    trigger_ready_timeout_ms : > 0: a software trigger first waits up to this long for the
                  device to be ready for one (``WaitForFrameTriggerReady``); 0 (default)
                  sends it at once: the poll costs ~1 ms per camera, too much for 50 at
                  15 fps, and a trigger that finds the device busy is lost and recorded
                  as a missed frame. A small rig, or a host whose emulated cameras may be
                  starved of CPU, can afford the wait.
    """

    emulated_cameras: int = 0
    image_dir: Path | None = None
    buffer_count: int = 8
    pixel_format: str | None = None
    trigger_line: str = "Line1"
    action_keys: ActionKeys = ActionKeys()
    trigger_ready_timeout_ms: int = 0

    def __post_init__(self) -> None:
        if self.buffer_count < 2:
            raise ValueError("PylonOptions.buffer_count must be >= 2")
        if self.trigger_ready_timeout_ms < 0:
            raise ValueError("PylonOptions.trigger_ready_timeout_ms must be >= 0")


class _RemovalHandler(pylon.ConfigurationEventHandler):  # type: ignore[name-defined]
    """Sets an event when pylon reports the device removed; never raises (pylon's thread)."""

    def __init__(self) -> None:
        super().__init__()
        self.removed = threading.Event()

    def OnCameraDeviceRemoved(self, camera: Any) -> None:
        self.removed.set()


class PylonCamera(SerialNumberCamera[PylonOptions]):
    """One Basler camera, found by serial number; the rig config's size is set as the
    sensor ROI (at offset 0, 0) on open."""

    backend = "pylon"
    kind = "pylon"
    buffered_grab = True  # pylon's grab engine fills the buffer pool; RetrieveResult dequeues

    @classmethod
    def _default_options(cls) -> PylonOptions:
        return PylonOptions()

    def _setup(self) -> None:
        self._camera: Any = None
        self._removal = _RemovalHandler()
        self._device_class = ""
        self._pixel_format = "Mono8"
        self._last_trigger_ns: int | None = None
        self._first_block_id: int | None = None

    # --- introspection --------------------------------------------------------------
    @property
    def instant_camera(self) -> Any:
        """The underlying ``pylon.InstantCamera`` (None while closed), for features this
        class does not wrap; changing acquisition settings under an armed camera is the
        caller's responsibility."""
        return self._camera

    @property
    def is_emulated(self) -> bool:
        return self._device_class == EMULATOR_CLASS

    def _node(self, name: str) -> Any:
        return self._camera.GetNodeMap().GetNode(name)

    def _exists(self, name: str) -> bool:
        node = self._node(name)  # a missing feature is a PlaceholderParameter, not None
        return node is not None and bool(node.IsValid())

    def _readable(self, name: str) -> bool:
        return self._exists(name) and bool(genicam.IsReadable(self._node(name)))

    def _writable(self, name: str) -> bool:
        return self._exists(name) and bool(genicam.IsWritable(self._node(name)))

    def _symbolics(self, name: str) -> tuple[str, ...]:
        return tuple(self._node(name).Symbolics) if self._readable(name) else ()

    def _set(self, name: str, value: Any, why: str) -> None:
        """Set a feature, turning GenICam's errors into ones that say what to do."""
        if not self._writable(name):
            raise UnsupportedFeatureError(
                self.camera_id, f"{self._info.model} has no writable {name} ({why})"
            )
        node = self._node(name)
        if isinstance(value, int) and not isinstance(value, bool) and hasattr(node, "Inc"):
            lo, hi, inc = int(node.Min), int(node.Max), int(node.Inc)
            if not lo <= value <= hi or (value - lo) % inc:
                raise UnsupportedFeatureError(
                    self.camera_id,
                    f"{name} = {value} is outside {lo}..{hi} (step {inc}) "
                    f"on {self._info.model} ({why})",
                )
        elif isinstance(value, float) and hasattr(node, "Min"):
            lo_f, hi_f = float(node.Min), float(node.Max)
            if not lo_f <= value <= hi_f:
                raise UnsupportedFeatureError(
                    self.camera_id,
                    f"{name} = {value:g} is outside {lo_f:g}..{hi_f:g} on {self._info.model} "
                    f"({why})",
                )
        try:
            node.SetValue(value)
        except genicam.GenericException as exc:
            raise CameraError(self.camera_id, f"setting {name} = {value!r} failed: {exc}") from None

    def _refresh_info(self) -> None:
        modes = trigger_modes(
            self._symbolics("TriggerSource"),
            self.options.trigger_line,
            action_keys=self._exists("ActionDeviceKey"),
        )
        device_info = self._camera.GetDeviceInfo()
        self._info = CameraInfo(
            camera_id=self.camera_id,
            backend=self.backend,
            model=device_info.GetModelName(),
            serial=self.serial,
            width=int(self._node("Width").Value),
            height=int(self._node("Height").Value),
            trigger_modes=modes,
        )

    # --- lifecycle ------------------------------------------------------------------
    def _do_open(self) -> None:
        if self.options.emulated_cameras:
            devices.enable_emulator(self.options.emulated_cameras)
        device_info = devices.find_device(self.serial)
        if device_info is None:
            raise CameraNotFoundError(self.camera_id, devices.not_found_message(self.serial))
        self._device_class = device_info.GetDeviceClass()
        factory = pylon.TlFactory.GetInstance()
        try:
            camera = pylon.InstantCamera(factory.CreateDevice(device_info))
            self._removal = _RemovalHandler()
            camera.RegisterConfiguration(
                self._removal, pylon.RegistrationMode_Append, pylon.Cleanup_None
            )
            camera.Open()
        except genicam.GenericException as exc:
            raise CameraError(
                self.camera_id,
                f"cannot open pylon device {self.serial}: {exc}; is it open in another "
                "program (pylon Viewer, another capture)?",
            ) from None
        self._camera = camera
        try:
            self._setup_device()
        except Exception:
            self._release_device()
            raise

    def _setup_device(self) -> None:
        self._camera.MaxNumBuffer.Value = self.options.buffer_count
        self._info = CameraInfo(
            self.camera_id,
            self.backend,
            model=self._camera.GetDeviceInfo().GetModelName(),
            serial=self.serial,
        )
        if self._size is not None:
            width, height = self._size
            for name in ("OffsetX", "OffsetY"):
                if self._writable(name):
                    self._node(name).SetValue(0)
            self._set("Width", width, "the rig config's image width")
            self._set("Height", height, "the rig config's image height")
        if self.options.pixel_format is not None:
            self._do_configure(CameraSettings(pixel_format=self.options.pixel_format))
        if self.options.image_dir is not None:
            self._serve_image_files(self.options.image_dir / self.camera_id)
        if self._readable("GevTimestampTickFrequency"):
            self._tick_ns = 1e9 / float(self._node("GevTimestampTickFrequency").Value)
        self._refresh_info()

    def _serve_image_files(self, folder: Path) -> None:
        if not self.is_emulated:
            raise UnsupportedFeatureError(
                self.camera_id,
                "PylonOptions.image_dir serves image files on emulated "
                "cameras only; remove it for real devices",
            )
        if not folder.is_dir():
            raise CameraError(
                self.camera_id,
                f"image folder {folder} does not exist; put this camera's "
                "frames there (PNG/TIFF/BMP matching Width, Height and PixelFormat)",
            )
        self._set("TestImageSelector", "Off", "serving image files")
        self._set("ImageFileMode", "On", "serving image files")
        self._set("ImageFilename", str(folder), "serving image files")

    def _do_configure(self, settings: CameraSettings) -> None:
        if settings.exposure_us is not None:
            if self._writable("ExposureAuto"):
                self._node("ExposureAuto").SetValue("Off")
            name = "ExposureTime" if self._exists("ExposureTime") else "ExposureTimeAbs"
            self._set(name, float(settings.exposure_us), "exposure in microseconds")
        if settings.gain_db is not None:
            if self._writable("GainAuto"):
                self._node("GainAuto").SetValue("Off")
            name = "Gain" if self._exists("Gain") else "GainAbs"
            self._set(name, float(settings.gain_db), "gain in dB")
        if settings.pixel_format is not None:
            name = self._device_pixel_format(settings.pixel_format, self._symbolics("PixelFormat"))
            self._set("PixelFormat", name, "pixel format")
        if settings.roi is not None:
            roi = settings.roi
            for name in ("OffsetX", "OffsetY"):  # offsets first at 0 so any size fits
                if self._writable(name):
                    self._node(name).SetValue(0)
            self._set("Width", roi.width, "ROI width")
            self._set("Height", roi.height, "ROI height")
            self._set("OffsetX", roi.x, "ROI x offset")
            self._set("OffsetY", roi.y, "ROI y offset")
        self._refresh_info()

    def _do_arm(self, mode: TriggerMode) -> None:
        if self._writable("TriggerSelector"):
            self._node("TriggerSelector").SetValue("FrameStart")
        if mode is TriggerMode.FREE_RUN:
            self._set("TriggerMode", "Off", "free-running acquisition")
        else:
            source = _TRIGGER_SOURCES.get(mode, self.options.trigger_line)
            self._set("TriggerMode", "On", "triggered acquisition")
            self._set("TriggerSource", source, f"{mode.value} trigger")
            if mode is TriggerMode.HARDWARE and self._writable("TriggerActivation"):
                self._node("TriggerActivation").SetValue("RisingEdge")
            if mode is TriggerMode.ACTION:
                self._write_action_keys()
        if self._writable("AcquisitionMode"):
            self._node("AcquisitionMode").SetValue("Continuous")
        self._pixel_format = str(self._node("PixelFormat").Value)
        self._first_block_id = None
        self._last_trigger_ns = None
        try:
            self._camera.StartGrabbing(pylon.GrabStrategy_OneByOne)
            # a trigger sent before the device is waiting for one is lost
            if mode is TriggerMode.SOFTWARE and not self._camera.WaitForFrameTriggerReady(
                1000, pylon.TimeoutHandling_Return
            ):
                raise CameraError(
                    self.camera_id, "the device did not get ready for triggers within 1 s"
                )
        except genicam.GenericException as exc:
            self._check_removed()
            raise CameraError(self.camera_id, f"cannot start grabbing: {exc}") from None

    def _write_action_keys(self) -> None:
        keys = self.options.action_keys
        if self._writable("ActionSelector"):
            self._node("ActionSelector").SetValue(1)
        self._set("ActionDeviceKey", keys.device_key, "action command device key")
        self._set("ActionGroupKey", keys.group_key, "action command group key")
        self._set("ActionGroupMask", keys.group_mask, "action command group mask")

    def _check_removed(self, *, probe: bool = True) -> None:
        """Raise if the device is gone.

        The removal callback's flag is free to read; ``probe`` also asks pylon, which
        talks to the device (~1.6 ms on the emulator), so the per-frame paths skip it
        until something has already failed.
        """
        if self._removal.removed.is_set() or (
            probe and self._camera is not None and self._camera.IsCameraDeviceRemoved()
        ):
            raise CameraDisconnectedError(
                self.camera_id,
                f"pylon device {self.serial} was removed; check its cable and power, then "
                "close() and open() the camera",
            )

    def _do_trigger(self) -> None:
        self._check_removed(probe=False)
        self._last_trigger_ns = time.time_ns()
        try:
            # by default no readiness poll (PylonOptions.trigger_ready_timeout_ms): a trigger
            # that finds the device busy is lost and shows up as a timeout plus a frame id
            # out of step
            if wait_ms := self.options.trigger_ready_timeout_ms:
                self._camera.WaitForFrameTriggerReady(wait_ms, pylon.TimeoutHandling_Return)
            self._camera.ExecuteSoftwareTrigger()
        except genicam.GenericException as exc:
            self._check_removed()
            raise CameraError(self.camera_id, f"software trigger failed: {exc}") from None

    def _do_grab(self, timeout_s: float) -> Frame:
        self._check_removed(probe=False)
        try:
            result = self._camera.RetrieveResult(
                max(1, round(timeout_s * 1000)), pylon.TimeoutHandling_Return
            )
        except genicam.GenericException as exc:
            self._check_removed()
            raise CameraError(self.camera_id, f"retrieving a frame failed: {exc}") from None
        if not result.IsValid():
            self._check_removed()
            raise CameraTimeoutError(
                self.camera_id,
                f"no frame within {timeout_s:.3g} s: a missed trigger (check the trigger "
                "wiring and that the rate leaves time for exposure and readout) or a "
                "stalled link",
            )
        try:
            return self._frame_from(result)
        finally:
            result.Release()

    def _frame_from(self, result: Any) -> Frame:
        arrival_ns = time.time_ns()
        block_id = int(result.GetBlockID())
        if not result.GrabSucceeded():
            raise IncompleteFrameError(
                self.camera_id,
                f"frame {block_id} arrived incomplete ({result.GetErrorDescription().strip()}); "
                "check the link bandwidth (packet size, inter-packet delay) and cabling",
            )
        width, height = int(result.GetWidth()), int(result.GetHeight())
        try:
            with result.GetArrayZeroCopy() as view:
                image = decode(view, width, height, self._pixel_format)
        except PixelFormatError as exc:
            raise UnsupportedFeatureError(self.camera_id, str(exc)) from None
        if self._first_block_id is None:
            self._first_block_id = block_id
        device_ticks = int(result.GetTimeStamp())
        if device_ticks:
            stamp, source = round(device_ticks * self._tick_ns), "device"
        elif self.trigger_mode is TriggerMode.SOFTWARE and self._last_trigger_ns is not None:
            stamp, source = self._last_trigger_ns, "host_trigger"
        else:
            stamp, source = arrival_ns, "host_arrival"
        return Frame(
            image=image,
            camera_id=self.camera_id,
            frame_id=block_id,
            trigger_index=block_id - self._first_block_id,
            timestamp_ns=stamp,
            meta={"timestamp_source": source, "pixel_format": self._pixel_format},
        )

    def _do_disarm(self) -> None:
        if self._camera is None:
            return
        try:
            self._camera.StopGrabbing()
            if not self._camera.IsCameraDeviceRemoved() and self._writable("TriggerMode"):
                self._node("TriggerMode").SetValue("Off")
        except genicam.GenericException as exc:
            if not self._camera.IsCameraDeviceRemoved():
                raise CameraError(self.camera_id, f"stopping acquisition failed: {exc}") from None

    def _do_close(self) -> None:
        self._release_device()

    def _release_device(self) -> None:
        camera, self._camera = self._camera, None
        if camera is None:
            return
        try:
            if camera.IsGrabbing():
                camera.StopGrabbing()
            camera.DeregisterConfiguration(self._removal)
            camera.Close()
            camera.DestroyDevice()
        except genicam.GenericException:
            pass  # a removed device cannot be closed cleanly; pylon has released it


register_backend("pylon", PylonCamera.from_config)
