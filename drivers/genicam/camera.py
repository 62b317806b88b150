"""GenICam GenTL cameras through harvesters: any vendor's producer (.cti) by path.

Features follow the GenICam SFNC names (``ExposureTime``, ``Gain``, ``PixelFormat``,
``Width``/``Height``/``OffsetX``/``OffsetY``, ``TriggerSelector``/``TriggerMode``/
``TriggerSource``/``TriggerSoftware``, ``ActionDeviceKey``...).  What the device lacks
gives :class:`UnsupportedFeatureError` naming the feature: the simulator producer
(``viky.cti``) has no exposure, gain, ROI offsets or triggers, only free-running
acquisition.

Buffers: harvesters announces ``buffer_count`` buffers; each fetched buffer is decoded
in one copy and requeued at once.  Frame ids are the producer's frame ids; timestamps
the device's where the producer reports them, else the host arrival time
(``Frame.meta["timestamp_source"]``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

from drivers.base import (
    CameraDisconnectedError,
    CameraError,
    CameraInfo,
    CameraNotFoundError,
    CameraSettings,
    CameraState,
    CameraTimeoutError,
    Frame,
    TriggerMode,
    UnsupportedFeatureError,
)
from drivers.genicam import producer
from drivers.genicam.device import SerialNumberCamera, trigger_modes
from drivers.genicam.errors import IncompleteFrameError
from drivers.genicam.pixels import PixelFormatError, decode
from drivers.genicam.sdk import swig_import_guard
from drivers.registry import BackendUnavailableError, register_backend
from drivers.trigger.action import ActionKeys

try:
    with swig_import_guard():
        from genicam import genapi, gentl
except ImportError as exc:  # pragma: no cover - the wheel is a project dependency
    raise BackendUnavailableError(
        f"the genicam backend needs the genicam and harvesters packages ({exc}); "
        "pip install genicam harvesters"
    ) from exc

# errors a producer raises when the device or its link is gone
_LINK_LOST = (
    gentl.IoException,
    gentl.InvalidHandleException,
    gentl.NotInitializedException,
    gentl.ClosedException,
)


@dataclass(frozen=True)
class GenTLOptions:
    """Backend options (``RigOptions.backend_options["genicam"]``).

    cti : the producer(s); None reads the ``STC_GENTL_CTI`` setting
    buffer_count : buffers announced to the producer per camera
    trigger_line : input line for HARDWARE mode
    free_run_fps : ``AcquisitionFrameRate`` set when armed FREE_RUN (None: as the device has it)
    action_keys : keys written for ACTION mode (a rig config with ``trigger.source:
                  action`` overrides them with its ``trigger.device``)
    """

    cti: Path | tuple[Path, ...] | None = None
    buffer_count: int = 8
    trigger_line: str = "Line1"
    free_run_fps: float | None = None
    action_keys: ActionKeys = ActionKeys()


class GenTLCamera(SerialNumberCamera[GenTLOptions]):
    """One GenTL device, found by serial number (or GenTL device id, or user-defined name)."""

    backend = "genicam"
    kind = "GenTL"

    @classmethod
    def _default_options(cls) -> GenTLOptions:
        return GenTLOptions()

    def _setup(self) -> None:
        self._harvester: Any = None
        self._acquirer: Any = None

    # --- features -------------------------------------------------------------------
    @property
    def node_map(self) -> Any:
        """The remote device's GenApi node map (None while closed)."""
        return self._acquirer.remote_device.node_map if self._acquirer is not None else None

    def _has(self, name: str) -> bool:
        return bool(self.node_map.has_node(name))

    def _node(self, name: str, why: str) -> Any:
        if not self._has(name):
            raise UnsupportedFeatureError(
                self.camera_id, f"{self._info.model} has no {name} feature, needed for {why}"
            )
        return self.node_map.get_node(name)

    def _set(self, name: str, value: Any, why: str) -> None:
        node = self._node(name, why)
        if not genapi.is_writable(node):
            raise UnsupportedFeatureError(
                self.camera_id, f"{name} on {self._info.model} is not writable now ({why})"
            )
        numeric = isinstance(value, int | float) and not isinstance(value, bool)
        if numeric and hasattr(node, "min") and not node.min <= value <= node.max:
            raise UnsupportedFeatureError(
                self.camera_id,
                f"{name} = {value} is outside {node.min}..{node.max} on {self._info.model} ({why})",
            )
        try:
            node.value = value
        except genapi.GenericException as exc:
            raise CameraError(self.camera_id, f"setting {name} = {value!r} failed: {exc}") from None

    def _symbolics(self, name: str) -> tuple[str, ...]:
        if not self._has(name):
            return ()
        return tuple(self.node_map.get_node(name).symbolics)

    def _refresh_info(self, model: str) -> None:
        modes = trigger_modes(
            self._symbolics("TriggerSource") if self._has("TriggerMode") else (),
            self.options.trigger_line,
            software_command=self._has("TriggerSoftware"),
            action_keys=self._has("ActionDeviceKey"),
        )
        nm = self.node_map
        self._info = CameraInfo(
            camera_id=self.camera_id,
            backend=self.backend,
            model=model,
            serial=self.serial,
            width=int(nm.get_node("Width").value) if self._has("Width") else 0,
            height=int(nm.get_node("Height").value) if self._has("Height") else 0,
            trigger_modes=modes,
        )

    # --- lifecycle ------------------------------------------------------------------
    def _do_open(self) -> None:
        producers = producer.resolve_producers(self.options.cti)
        harvester = producer.acquire_harvester(producers)
        try:
            device = self._find(harvester)
            acquirer = harvester.create(device)
        except gentl.GenericException as exc:
            producer.release_harvester(harvester)
            raise CameraError(
                self.camera_id,
                f"cannot open GenTL device {self.serial}: {exc}; is another program using it?",
            ) from None
        except Exception:
            producer.release_harvester(harvester)
            raise
        self._harvester, self._acquirer = harvester, acquirer
        try:
            acquirer.num_buffers = max(self.options.buffer_count, acquirer.min_num_buffers)
            self._info = CameraInfo(
                self.camera_id, self.backend, model=device.model, serial=self.serial
            )
            if self._size is not None:
                self._set("Width", self._size[0], "the rig config's image width")
                self._set("Height", self._size[1], "the rig config's image height")
            if self._has("GevTimestampTickFrequency"):
                self._tick_ns = 1e9 / float(
                    self.node_map.get_node("GevTimestampTickFrequency").value
                )
            self._refresh_info(device.model)
        except Exception:
            self._release()
            raise

    def _find(self, harvester: Any) -> Any:
        def matches(info: Any) -> bool:
            return self.serial in _identities(info)

        found = [d for d in harvester.device_info_list if matches(d)]
        if not found:  # plugged in since the last enumeration?
            harvester.update()
            found = [d for d in harvester.device_info_list if matches(d)]
        if not found:
            seen = ", ".join(f"{d.serial_number} ({d.model})" for d in harvester.device_info_list)
            raise CameraNotFoundError(
                self.camera_id,
                f"no GenTL device with serial {self.serial}; the producer(s) "
                f"{', '.join(str(p) for p in producer.resolve_producers(self.options.cti))} "
                f"see {seen or 'none'}; check the cable, power and network settings",
            )
        return found[0]

    def _do_configure(self, settings: CameraSettings) -> None:
        if settings.exposure_us is not None:
            if self._has("ExposureAuto"):
                self._set("ExposureAuto", "Off", "manual exposure")
            name = "ExposureTimeAbs" if self._has("ExposureTimeAbs") else "ExposureTime"
            self._set(name, float(settings.exposure_us), "exposure in microseconds")
        if settings.gain_db is not None:
            if self._has("GainAuto"):
                self._set("GainAuto", "Off", "manual gain")
            self._set("Gain", float(settings.gain_db), "gain in dB")
        if settings.pixel_format is not None:
            name = self._device_pixel_format(settings.pixel_format, self._symbolics("PixelFormat"))
            self._set("PixelFormat", name, "pixel format")
        if settings.roi is not None:
            roi = settings.roi
            needs_offset = roi.x != 0 or roi.y != 0
            if needs_offset or self._has("OffsetX"):
                for name in ("OffsetX", "OffsetY"):
                    self._set(name, 0, "ROI offsets")
            self._set("Width", roi.width, "ROI width")
            self._set("Height", roi.height, "ROI height")
            if needs_offset:
                self._set("OffsetX", roi.x, "ROI x offset")
                self._set("OffsetY", roi.y, "ROI y offset")
        self._refresh_info(self._info.model)

    def _do_arm(self, mode: TriggerMode) -> None:
        if self._has("TriggerSelector"):
            self._set("TriggerSelector", "FrameStart", "frame triggering")
        if mode is TriggerMode.FREE_RUN:
            if self._has("TriggerMode"):
                self._set("TriggerMode", "Off", "free-running acquisition")
            if self.options.free_run_fps is not None:
                if self._has("AcquisitionFrameRateEnable"):
                    self._set("AcquisitionFrameRateEnable", True, "a fixed frame rate")
                self._set(
                    "AcquisitionFrameRate",
                    float(self.options.free_run_fps),
                    "the free-running frame rate",
                )
        else:
            source = {TriggerMode.SOFTWARE: "Software", TriggerMode.ACTION: "Action1"}.get(
                mode, self.options.trigger_line
            )
            self._set("TriggerMode", "On", "triggered acquisition")
            self._set("TriggerSource", source, f"{mode.value} trigger")
            if mode is TriggerMode.HARDWARE and self._has("TriggerActivation"):
                self._set("TriggerActivation", "RisingEdge", "hardware trigger edge")
            if mode is TriggerMode.ACTION:
                keys = self.options.action_keys
                if self._has("ActionSelector"):
                    self._set("ActionSelector", 1, "action command 1")
                self._set("ActionDeviceKey", keys.device_key, "action commands")
                self._set("ActionGroupKey", keys.group_key, "action commands")
                self._set("ActionGroupMask", keys.group_mask, "action commands")
        try:
            self._acquirer.start()
        except _LINK_LOST as exc:
            self._lost(exc)
        except gentl.GenericException as exc:
            raise CameraError(self.camera_id, f"cannot start acquisition: {exc}") from None

    def _lost(self, exc: Exception) -> NoReturn:
        raise CameraDisconnectedError(
            self.camera_id,
            f"GenTL device {self.serial} is gone ({type(exc).__name__}: {exc}); check its "
            "cable and power, then close() and open() the camera",
        ) from None

    def _do_trigger(self) -> None:
        try:
            self.node_map.get_node("TriggerSoftware").execute()
        except _LINK_LOST as exc:
            self._lost(exc)
        except (gentl.GenericException, genapi.GenericException) as exc:
            raise CameraError(self.camera_id, f"software trigger failed: {exc}") from None

    def _do_grab(self, timeout_s: float) -> Frame:
        try:
            buffer = self._acquirer.fetch(timeout=timeout_s)
        except gentl.TimeoutException:
            raise CameraTimeoutError(
                self.camera_id,
                f"no frame within {timeout_s:.3g} s: a missed trigger, a frame rate below "
                "1/timeout, or a stalled link",
            ) from None
        except _LINK_LOST as exc:
            self._lost(exc)
        arrival_ns = time.time_ns()
        try:
            return self._frame_from(buffer, arrival_ns)
        finally:
            buffer.queue()

    def _frame_from(self, buffer: Any, arrival_ns: int) -> Frame:
        components = buffer.payload.components
        if not components:
            raise IncompleteFrameError(self.camera_id, "a buffer without image data arrived")
        component = components[0]
        pixel_format = str(component.data_format)
        try:
            image = decode(
                component.data, int(component.width), int(component.height), pixel_format
            )
        except PixelFormatError as exc:
            raise UnsupportedFeatureError(self.camera_id, str(exc)) from None
        stamp, source = self._device_timestamp(buffer)
        if stamp is None:
            stamp, source = arrival_ns, "host_arrival"
        frame_id = int(buffer.frame_id)
        return Frame(
            image=image,
            camera_id=self.camera_id,
            frame_id=frame_id,
            trigger_index=frame_id,
            timestamp_ns=stamp,
            meta={"timestamp_source": source, "pixel_format": pixel_format},
        )

    def _device_timestamp(self, buffer: Any) -> tuple[int | None, str]:
        try:
            return int(buffer.timestamp_ns), "device"
        except gentl.GenericException:
            pass
        try:
            ticks = int(buffer.timestamp)
        except gentl.GenericException:
            return None, ""
        return (round(ticks * self._tick_ns), "device") if ticks else (None, "")

    def _do_disarm(self) -> None:
        try:
            self._acquirer.stop()
            if self._has("TriggerMode"):
                self.node_map.get_node("TriggerMode").value = "Off"
        except (gentl.GenericException, genapi.GenericException) as exc:
            if self.state is not CameraState.DISCONNECTED:
                raise CameraError(self.camera_id, f"stopping acquisition failed: {exc}") from None

    def _do_close(self) -> None:
        self._release()

    def _release(self) -> None:
        acquirer, self._acquirer = self._acquirer, None
        harvester, self._harvester = self._harvester, None
        try:
            if acquirer is not None:
                acquirer.destroy()
        finally:
            if harvester is not None:
                producer.release_harvester(harvester)


def _identities(info: Any) -> tuple[str, ...]:
    """Serial, GenTL id and user-defined name of a device (those the producer reports)."""
    names = []
    for attribute in ("serial_number", "id_", "user_defined_name"):
        try:
            value = getattr(info, attribute)
        except gentl.GenericException:  # "not supported by the device"
            continue
        if value:
            names.append(str(value))
    return tuple(names)


register_backend("genicam", GenTLCamera.from_config)
