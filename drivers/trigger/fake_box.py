# Descriptor fields carry the USB specification's names, which is how pyusb reads them.
# ruff: noqa: N815
"""A transport-level fake of the STC trigger box: a pyusb backend object.

``usb.core.find(backend=FakeBoxBackend([...]))`` enumerates the fake boxes, and every
``Device.ctrl_transfer`` the real client issues lands in :meth:`FakeBoxBackend.ctrl_transfer`,
which answers the standard GET_DESCRIPTOR requests (language ids, strings) and the
vendor requests of :mod:`drivers.trigger.box_protocol` the way the firmware does (see
``docs/trigger-box-protocol.md``).  So tests run the real pyusb code path and the real
client; only the wire is replaced.

Not imported by any runtime code path; tests and demos only.
"""

from __future__ import annotations

import array
import errno
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field

import usb.backend
import usb.core

from drivers.trigger import box_protocol as proto

_GET_DESCRIPTOR = 0x06
_DESC_STRING = 0x03
_LANGID_EN_US = 0x0409


@dataclass
class _DeviceDescriptor:
    idVendor: int
    idProduct: int
    bus: int
    address: int
    bLength: int = 18
    bDescriptorType: int = 0x01
    bcdUSB: int = 0x0200
    bDeviceClass: int = 0xFF
    bDeviceSubClass: int = 0
    bDeviceProtocol: int = 0
    bMaxPacketSize0: int = 64
    bcdDevice: int = 0x0100
    iManufacturer: int = 1
    iProduct: int = 2
    iSerialNumber: int = 3
    bNumConfigurations: int = 1
    port_number: int | None = None
    port_numbers: tuple[int, ...] | None = None
    speed: int | None = None


@dataclass
class _ConfigurationDescriptor:
    bLength: int = 9
    bDescriptorType: int = 0x02
    wTotalLength: int = 18
    bNumInterfaces: int = 1
    bConfigurationValue: int = 1
    iConfiguration: int = 0
    bmAttributes: int = 0x80
    bMaxPower: int = 50
    extra_descriptors: list[int] = field(default_factory=list)


@dataclass
class _InterfaceDescriptor:
    bLength: int = 9
    bDescriptorType: int = 0x04
    bInterfaceNumber: int = 0
    bAlternateSetting: int = 0
    bNumEndpoints: int = 0
    bInterfaceClass: int = 0xFF
    bInterfaceSubClass: int = 0
    bInterfaceProtocol: int = 0
    iInterface: int = 0
    extra_descriptors: list[int] = field(default_factory=list)


class _StallError(Exception):
    """The firmware stalls endpoint 0: pyusb sees USBError(errno EPIPE)."""


@dataclass
class FakeTriggerBox:
    """The firmware's state machine, with a clock it can be driven by.

    ``clock`` returns nanoseconds (default ``time.monotonic_ns``); pulses of a train are
    emitted at ``start + i / rate``.  ``overload_after``: after that many pulses the
    outputs shut down with ``OUTPUT_OVERLOAD`` (a shorted cable).
    """

    serial: str = "STC-TB-0001"
    vendor_id: int = proto.DEFAULT_VENDOR_ID
    product_id: int = proto.DEFAULT_PRODUCT_ID
    outputs: int = 8
    max_rate_mhz: int = 1_000_000
    protocol: tuple[int, int] = proto.PROTOCOL_VERSION
    permission_denied: bool = False
    overload_after: int | None = None
    clock: Callable[[], int] = time.monotonic_ns
    manufacturer: str = "STC"
    product: str = "STC trigger box"

    rate_mhz: int = 30_000
    pulse_width_us: int = 100
    armed: bool = False
    output_mask: int = 0
    fault: proto.BoxFault = proto.BoxFault.NONE
    requests: list[proto.Request] = field(default_factory=list)
    _done: int = 0
    _requested: int = 0
    _train_start_ns: int | None = None
    _train_length: int = 0

    # --- pulse model -------------------------------------------------------------
    def _train_pulses(self, now_ns: int) -> int:
        if self._train_start_ns is None:
            return 0
        elapsed_pulses = (now_ns - self._train_start_ns) * self.rate_mhz // 1_000_000_000_000 + 1
        if self._train_length:
            elapsed_pulses = min(elapsed_pulses, self._train_length)
        return int(elapsed_pulses)

    def emitted(self) -> int:
        """Pulses driven on the outputs since ARM (what GET_COUNTER reports)."""
        total = self._done + self._train_pulses(self.clock())
        if self.overload_after is not None and total >= self.overload_after:
            self.fault = proto.BoxFault.OUTPUT_OVERLOAD
            return self.overload_after
        return total

    def _firing(self) -> bool:
        if self._train_start_ns is None or self.fault is not proto.BoxFault.NONE:
            return False
        return not self._train_length or self._train_pulses(self.clock()) < self._train_length

    def state(self) -> proto.BoxState:
        if not self.armed:
            return proto.BoxState.IDLE
        return proto.BoxState.FIRING if self._firing() else proto.BoxState.ARMED

    def _end_train(self) -> None:
        self._done = self.emitted()
        self._train_start_ns = None
        self._train_length = 0

    # --- requests ----------------------------------------------------------------
    def handle_out(self, request: int, value: int, index: int, data: bytes) -> None:
        req = proto.Request(request)
        self.requests.append(req)
        if req is proto.Request.SET_RATE:
            rate_mhz, width_us = proto.unpack_rate(data)
            if not 0 < rate_mhz <= self.max_rate_mhz:
                self.fault = proto.BoxFault.RATE_TOO_HIGH
                raise _StallError
            if width_us * rate_mhz >= 1_000_000_000:
                raise _StallError
            self.rate_mhz, self.pulse_width_us = rate_mhz, width_us
            self.fault = proto.BoxFault.NONE
        elif req is proto.Request.ARM:
            self._end_train()
            self.armed = bool(value)
            self.output_mask = index
            if self.armed:
                self._done = 0
                self._requested = 0
                self.fault = proto.BoxFault.NONE
        elif req is proto.Request.FIRE:
            if not self.armed or self.fault is not proto.BoxFault.NONE or self._firing():
                raise _StallError
            self._end_train()
            n_pulses = proto.unpack_fire(data)
            self._train_start_ns = self.clock()
            self._train_length = n_pulses
            self._requested += n_pulses
        elif req is proto.Request.STOP:
            self._end_train()
        else:
            raise _StallError

    def handle_in(self, request: int) -> bytes:
        req = proto.Request(request)
        self.requests.append(req)
        if req is proto.Request.GET_INFO:
            major, minor = self.protocol
            return proto.BoxInfo(major, minor, self.outputs, self.max_rate_mhz).pack()
        if req is proto.Request.GET_COUNTER:
            return proto.PulseCounter(self.emitted(), self._requested).pack()
        if req is proto.Request.GET_STATUS:
            emitted = self.emitted()  # updates the fault flag
            del emitted
            return proto.BoxStatus(self.state(), self.fault).pack()
        raise _StallError

    def string(self, index: int) -> str | None:
        return {1: self.manufacturer, 2: self.product, 3: self.serial}.get(index)


class _Handle:
    def __init__(self, box: FakeTriggerBox) -> None:
        self.box = box
        self.configuration = 1


class FakeBoxBackend(usb.backend.IBackend):
    """A pyusb backend whose bus holds only the given fake boxes."""

    def __init__(self, boxes: Sequence[FakeTriggerBox]) -> None:
        self.boxes = list(boxes)
        self.open_handles = 0

    def enumerate_devices(self) -> Iterator[FakeTriggerBox]:
        yield from self.boxes

    def get_parent(self, dev: FakeTriggerBox) -> None:
        return None

    def get_device_descriptor(self, dev: FakeTriggerBox) -> _DeviceDescriptor:
        return _DeviceDescriptor(
            idVendor=dev.vendor_id,
            idProduct=dev.product_id,
            bus=1,
            address=2 + self.boxes.index(dev),
        )

    def get_configuration_descriptor(
        self, dev: FakeTriggerBox, config: int
    ) -> _ConfigurationDescriptor:
        if config != 0:
            raise IndexError("the trigger box has one configuration")
        return _ConfigurationDescriptor()

    def get_interface_descriptor(
        self, dev: FakeTriggerBox, intf: int, alt: int, config: int
    ) -> _InterfaceDescriptor:
        if (intf, alt, config) != (0, 0, 0):
            raise IndexError("the trigger box has one interface")
        return _InterfaceDescriptor()

    def get_endpoint_descriptor(
        self, dev: FakeTriggerBox, ep: int, intf: int, alt: int, config: int
    ) -> None:
        raise IndexError("the trigger box has only endpoint 0")

    def open_device(self, dev: FakeTriggerBox) -> _Handle:
        if dev.permission_denied:  # what libusb reports without a udev rule
            raise usb.core.USBError(
                "Access denied (insufficient permissions)", error_code=-3, errno=errno.EACCES
            )
        self.open_handles += 1
        return _Handle(dev)

    def close_device(self, dev_handle: _Handle) -> None:
        self.open_handles -= 1

    def set_configuration(self, dev_handle: _Handle, config_value: int) -> None:
        dev_handle.configuration = config_value

    def get_configuration(self, dev_handle: _Handle) -> int:
        return dev_handle.configuration

    def claim_interface(self, dev_handle: _Handle, intf: int) -> None:
        return None

    def release_interface(self, dev_handle: _Handle, intf: int) -> None:
        return None

    def ctrl_transfer(
        self,
        dev_handle: _Handle,
        bmRequestType: int,
        bRequest: int,
        wValue: int,
        wIndex: int,
        data: array.array,
        timeout: int,
    ) -> int:
        box = dev_handle.box
        try:
            if bmRequestType == 0x80 and bRequest == _GET_DESCRIPTOR:
                answer = self._descriptor(box, wValue, wIndex)
            elif bmRequestType == proto.REQUEST_TYPE_OUT:
                box.handle_out(bRequest, wValue, wIndex, data.tobytes())
                return len(data) * data.itemsize
            elif bmRequestType == proto.REQUEST_TYPE_IN:
                answer = box.handle_in(bRequest)
            else:
                raise _StallError
        except (_StallError, ValueError):
            raise usb.core.USBError("Pipe error", error_code=-9, errno=errno.EPIPE) from None
        n = min(len(answer), len(data))
        data[:n] = array.array("B", answer[:n])
        return n

    @staticmethod
    def _descriptor(box: FakeTriggerBox, w_value: int, w_index: int) -> bytes:
        desc_type, desc_index = w_value >> 8, w_value & 0xFF
        if desc_type != _DESC_STRING:
            raise _StallError
        if desc_index == 0:
            body = _LANGID_EN_US.to_bytes(2, "little")
        else:
            text = box.string(desc_index)
            if text is None or w_index != _LANGID_EN_US:
                raise _StallError
            body = text.encode("utf-16-le")
        return bytes([2 + len(body), _DESC_STRING]) + body
