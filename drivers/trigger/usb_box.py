"""USB trigger box client (pyusb) and the rig trigger that drives it.

The box turns vendor requests (:mod:`drivers.trigger.box_protocol`) into TTL pulses on
its outputs, wired to the cameras' trigger input lines; cameras are armed with
:attr:`drivers.base.TriggerMode.HARDWARE`.

Everything goes through ``usb.core.find`` and ``Device.ctrl_transfer``; ``backend`` is
pyusb's own backend argument (libusb-1.0 when omitted; the tests pass the transport-level
fake in :mod:`drivers.trigger.fake_box`).
"""

from __future__ import annotations

import errno
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import usb.core
import usb.util

from drivers.base import Camera, Trigger, TriggerMode
from drivers.trigger import box_protocol as proto

if TYPE_CHECKING:
    from drivers.base import DeviceInfo

UDEV_RULE_PATH = "/etc/udev/rules.d/99-stc-trigger.rules"


class TriggerBoxError(RuntimeError):
    """Base of the trigger box errors; the message says what to do."""


class TriggerBoxNotFoundError(TriggerBoxError):
    """No box with the given ids (and serial) is on the bus."""


class TriggerBoxPermissionError(TriggerBoxError):
    """The box is present but this user may not open it (no udev rule)."""


class TriggerBoxProtocolError(TriggerBoxError):
    """The box refused a request (stall) or answered with something unexpected."""


@dataclass(frozen=True)
class BoxIdentity:
    """How to find a box: USB ids and, with several boxes, the serial number."""

    vendor_id: int = proto.DEFAULT_VENDOR_ID
    product_id: int = proto.DEFAULT_PRODUCT_ID
    serial: str | None = None

    @classmethod
    def parse(cls, text: str | None) -> BoxIdentity:
        """``"vid:pid"`` or ``"vid:pid:serial"`` in hex (as ``lsusb`` prints); None: defaults."""
        if not text:
            return cls()
        parts = text.split(":")
        if len(parts) not in (2, 3):
            raise ValueError(
                f"trigger box {text!r}: expected 'vid:pid' or 'vid:pid:serial' in hex, "
                "e.g. '1209:0001'"
            )
        try:
            vendor_id, product_id = int(parts[0], 16), int(parts[1], 16)
        except ValueError:
            raise ValueError(f"trigger box {text!r}: vid and pid must be hex numbers") from None
        return cls(vendor_id, product_id, parts[2] if len(parts) == 3 else None)

    def __str__(self) -> str:
        ids = f"{self.vendor_id:04x}:{self.product_id:04x}"
        return f"{ids} (serial {self.serial})" if self.serial else ids


def _udev_hint(identity: BoxIdentity) -> str:
    return (
        f"add the udev rule docs/udev/99-stc-trigger.rules to {UDEV_RULE_PATH} "
        f'(SUBSYSTEM=="usb", ATTRS{{idVendor}}=="{identity.vendor_id:04x}", '
        f'ATTRS{{idProduct}}=="{identity.product_id:04x}", MODE="0660", GROUP="plugdev"), '
        "run 'sudo udevadm control --reload-rules && sudo udevadm trigger', add your user "
        "to the plugdev group and re-plug the box"
    )


def _is_permission_error(exc: usb.core.USBError) -> bool:
    return exc.errno in (errno.EACCES, errno.EPERM)


class UsbTriggerBox:
    """One opened trigger box. Use :meth:`find` to get one."""

    def __init__(self, device: usb.core.Device, identity: BoxIdentity, timeout_ms: int = 500):
        self._device = device
        self.identity = identity
        self.timeout_ms = timeout_ms

    @classmethod
    def find(
        cls, identity: BoxIdentity | None = None, *, backend: Any = None, timeout_ms: int = 500
    ) -> UsbTriggerBox:
        """Find and open the box; checks the protocol version it speaks."""
        identity = identity or BoxIdentity()
        try:
            candidates = list(
                usb.core.find(
                    find_all=True,
                    backend=backend,
                    idVendor=identity.vendor_id,
                    idProduct=identity.product_id,
                )
            )
        except usb.core.NoBackendError:
            raise TriggerBoxError(
                "pyusb found no USB backend: install libusb-1.0 "
                "(Debian/Ubuntu: apt-get install libusb-1.0-0)"
            ) from None
        if not candidates:
            raise TriggerBoxNotFoundError(
                f"no trigger box {identity} on USB: check the cable and power, that 'lsusb' "
                f"lists {identity.vendor_id:04x}:{identity.product_id:04x}, and the "
                "trigger.device ids in the rig YAML"
            )
        device = cls._select(candidates, identity)
        box = cls(device, identity, timeout_ms)
        info = box.info()
        if info.protocol_major != proto.PROTOCOL_VERSION[0]:
            raise TriggerBoxProtocolError(
                f"trigger box {identity} speaks protocol {info.protocol_major}."
                f"{info.protocol_minor}; this driver speaks {proto.PROTOCOL_VERSION[0]}.x: "
                "update the box firmware or the STC drivers"
            )
        return box

    @staticmethod
    def _select(candidates: list[usb.core.Device], identity: BoxIdentity) -> usb.core.Device:
        if identity.serial is None:
            if len(candidates) > 1:
                raise TriggerBoxNotFoundError(
                    f"{len(candidates)} trigger boxes {identity} on USB; name one by serial "
                    "in the rig YAML (trigger.device: 'vid:pid:serial')"
                )
            return candidates[0]
        serials = []
        for device in candidates:
            try:
                serial = device.serial_number
            except usb.core.USBError as exc:
                if _is_permission_error(exc):
                    raise TriggerBoxPermissionError(
                        f"trigger box {identity}: permission denied reading its serial "
                        f"number; {_udev_hint(identity)}"
                    ) from None
                raise
            except ValueError:  # pyusb: no langids, the usual face of missing permissions
                raise TriggerBoxPermissionError(
                    f"trigger box {identity}: cannot read its serial number (permission "
                    f"denied?); {_udev_hint(identity)}"
                ) from None
            if serial == identity.serial:
                return device
            serials.append(serial)
        raise TriggerBoxNotFoundError(
            f"no trigger box with serial {identity.serial!r}; boxes seen: "
            f"{', '.join(str(s) for s in serials)}"
        )

    # --- transfers ------------------------------------------------------------------
    def _out(
        self, request: proto.Request, value: int = 0, index: int = 0, data: bytes = b""
    ) -> None:
        try:
            written = self._device.ctrl_transfer(
                proto.REQUEST_TYPE_OUT, int(request), value, index, data, self.timeout_ms
            )
        except usb.core.USBError as exc:
            raise self._translate(exc, request) from None
        if written != len(data):
            raise TriggerBoxProtocolError(
                f"trigger box {self.identity}: {request.name} wrote {written} of {len(data)} bytes"
            )

    def _in(self, request: proto.Request) -> bytes:
        length = proto.IN_LENGTHS[request]
        try:
            data = self._device.ctrl_transfer(
                proto.REQUEST_TYPE_IN, int(request), 0, 0, length, self.timeout_ms
            )
        except usb.core.USBError as exc:
            raise self._translate(exc, request) from None
        if len(data) != length:
            raise TriggerBoxProtocolError(
                f"trigger box {self.identity}: {request.name} answered {len(data)} bytes, "
                f"expected {length}"
            )
        return bytes(data)

    def _translate(self, exc: usb.core.USBError, request: proto.Request) -> TriggerBoxError:
        if _is_permission_error(exc):
            return TriggerBoxPermissionError(
                f"trigger box {self.identity}: permission denied; {_udev_hint(self.identity)}"
            )
        if exc.errno == errno.EPIPE:
            return TriggerBoxProtocolError(
                f"trigger box {self.identity} refused {request.name} (stall); read its "
                "status: a fault, a rate above its maximum, or FIRE before ARM"
            )
        if exc.errno in (errno.ENODEV, errno.ENOENT, errno.ESHUTDOWN):
            return TriggerBoxNotFoundError(
                f"trigger box {self.identity} went away during {request.name}: check the "
                "USB cable, then find() it again"
            )
        return TriggerBoxError(f"trigger box {self.identity}: {request.name} failed: {exc}")

    # --- requests -------------------------------------------------------------------
    def info(self) -> proto.BoxInfo:
        return proto.BoxInfo.unpack(self._in(proto.Request.GET_INFO))

    def set_rate(self, rate_hz: float, pulse_width_us: int = 100) -> None:
        """Pulse rate for trains and the length of every pulse."""
        if rate_hz <= 0:
            raise ValueError("trigger rate must be > 0 Hz")
        if not 1 <= pulse_width_us < 1e6 / rate_hz:
            raise ValueError(
                f"pulse width {pulse_width_us} us must be >= 1 and shorter than the period "
                f"{1e6 / rate_hz:.0f} us"
            )
        self._out(proto.Request.SET_RATE, data=proto.pack_rate(rate_hz, pulse_width_us))

    def arm(self, output_mask: int = 0) -> None:
        """Arm the outputs in ``output_mask`` (0: all) and clear the pulse counter."""
        self._out(proto.Request.ARM, value=1, index=output_mask)

    def disarm(self) -> None:
        self._out(proto.Request.ARM, value=0)

    def fire(self, n_pulses: int = 1) -> None:
        """Emit ``n_pulses`` at the set rate (the first at once); 0 runs until :meth:`stop`."""
        if n_pulses < 0:
            raise ValueError("n_pulses must be >= 0")
        self._out(proto.Request.FIRE, data=proto.pack_fire(n_pulses))

    def stop(self) -> None:
        self._out(proto.Request.STOP)

    def read_counter(self) -> proto.PulseCounter:
        return proto.PulseCounter.unpack(self._in(proto.Request.GET_COUNTER))

    def status(self) -> proto.BoxStatus:
        return proto.BoxStatus.unpack(self._in(proto.Request.GET_STATUS))

    def close(self) -> None:
        usb.util.dispose_resources(self._device)


class UsbTriggerBoxTrigger(Trigger):
    """Rig trigger source: one box pulse per ``fire``, cameras armed for HARDWARE.

    After each pulse the box's counter is read back; ``missed_pulses`` counts fires the
    box did not turn into a pulse (a fault on the box, a lost request).
    """

    camera_mode = TriggerMode.HARDWARE

    def __init__(self, box: UsbTriggerBox, rate_hz: float, *, pulse_width_us: int = 100) -> None:
        super().__init__()
        self.box = box
        self.rate_hz = rate_hz
        self.pulse_width_us = pulse_width_us
        self.missed_pulses = 0

    def _do_arm(self, cameras: list[Camera]) -> None:
        self.box.set_rate(self.rate_hz, self.pulse_width_us)
        self.box.arm()
        self.fired = 0
        self.missed_pulses = 0

    def _do_fire(self, index: int) -> None:
        self.box.fire(1)
        counter = self.box.read_counter()
        self.missed_pulses = max(0, index + 1 - counter.emitted)

    def close(self) -> None:
        try:
            self.box.disarm()
        finally:
            self.box.close()


def list_trigger_boxes(
    identity: BoxIdentity | None = None, *, backend: Any = None
) -> list[DeviceInfo]:
    """Trigger boxes on USB, for ``stc rig list`` (unreadable serials show as accessible=False)."""
    from drivers.base import DeviceInfo

    identity = identity or BoxIdentity()
    try:
        found = usb.core.find(
            find_all=True,
            backend=backend,
            idVendor=identity.vendor_id,
            idProduct=identity.product_id,
        )
        candidates = list(found)
    except usb.core.NoBackendError:
        raise TriggerBoxError(
            "pyusb found no USB backend: install libusb-1.0 (apt-get install libusb-1.0-0)"
        ) from None
    out = []
    for device in candidates:
        try:
            serial, product, accessible = device.serial_number or "", device.product or "", True
        except (usb.core.USBError, ValueError):
            serial, product, accessible = "", "", False
        out.append(
            DeviceInfo(
                backend="trigger-box",
                serial=serial,
                model=product or "STC trigger box",
                vendor=f"{device.idVendor:04x}:{device.idProduct:04x}",
                name=f"usb bus {device.bus} address {device.address}",
                transport="usb",
                accessible=accessible,
            )
        )
    return out
