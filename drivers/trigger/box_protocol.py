"""The STC USB trigger box control protocol: vendor requests on endpoint 0.

The full description, with the device's behaviour on each request, is
``docs/trigger-box-protocol.md``; this module is its single source of numbers.  The
client (:mod:`drivers.trigger.usb_box`) and the transport-level fake used by the tests
(:mod:`drivers.trigger.fake_box`) both encode and decode through these functions.

All multi-byte fields are little-endian.
"""

from __future__ import annotations

import dataclasses
import enum
import struct
import typing
from dataclasses import dataclass
from typing import ClassVar, Self

DEFAULT_VENDOR_ID = 0x1209
"""pid.codes, the open-hardware vendor id."""
DEFAULT_PRODUCT_ID = 0x0001
"""pid.codes test PID, used by prototype boxes; production boxes carry their own pair."""
PROTOCOL_VERSION = (1, 0)

REQUEST_TYPE_OUT = 0x40
"""bmRequestType: host-to-device, vendor, device recipient."""
REQUEST_TYPE_IN = 0xC0
"""bmRequestType: device-to-host, vendor, device recipient."""


class Request(enum.IntEnum):
    """bRequest codes."""

    GET_INFO = 0x01
    """IN, 8 bytes: :class:`BoxInfo`."""
    SET_RATE = 0x02
    """OUT, 8 bytes: pulse rate (u32, millihertz), pulse width (u32, microseconds)."""
    ARM = 0x03
    """OUT, no data: wValue 1 arms (clears the counter), 0 disarms; wIndex output mask."""
    FIRE = 0x04
    """OUT, 4 bytes: number of pulses (u32) at the set rate; 0 runs until STOP."""
    STOP = 0x05
    """OUT, no data: ends a pulse train."""
    GET_COUNTER = 0x06
    """IN, 8 bytes: :class:`PulseCounter`."""
    GET_STATUS = 0x07
    """IN, 4 bytes: :class:`BoxStatus`."""


class BoxState(enum.IntEnum):
    IDLE = 0
    ARMED = 1
    FIRING = 2


class BoxFault(enum.IntEnum):
    NONE = 0
    OUTPUT_OVERLOAD = 1
    """An output is shorted or over-loaded; check the trigger cables."""
    RATE_TOO_HIGH = 2
    """The requested rate exceeds the box's maximum (see GET_INFO)."""


class _Payload:
    """A fixed-size payload: the dataclass's fields in order, each an int or an int enum,
    packed by ``_FORMAT``."""

    _FORMAT: ClassVar[str]

    def pack(self) -> bytes:
        values = (int(getattr(self, f.name)) for f in dataclasses.fields(self))  # type: ignore[arg-type]
        return struct.pack(self._FORMAT, *values)

    @classmethod
    def unpack(cls, data: bytes) -> Self:
        types = typing.get_type_hints(cls)
        names = [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]
        values = struct.unpack(cls._FORMAT, bytes(data))
        return cls(**{name: types[name](value) for name, value in zip(names, values, strict=True)})


@dataclass(frozen=True)
class BoxInfo(_Payload):
    protocol_major: int
    protocol_minor: int
    outputs: int
    """Number of trigger outputs (each drives one camera line or a daisy chain)."""
    max_rate_mhz: int
    """Highest pulse rate, millihertz."""

    _FORMAT = "<BBBxI"


@dataclass(frozen=True)
class PulseCounter(_Payload):
    emitted: int
    """Pulses driven on the outputs since ARM."""
    requested: int
    """Pulses asked for by FIRE since ARM (0 for a train that runs until STOP)."""

    _FORMAT = "<II"


@dataclass(frozen=True)
class BoxStatus(_Payload):
    state: BoxState
    fault: BoxFault

    _FORMAT = "<BBxx"


IN_LENGTHS = {Request.GET_INFO: 8, Request.GET_COUNTER: 8, Request.GET_STATUS: 4}


def pack_rate(rate_hz: float, pulse_width_us: int) -> bytes:
    """SET_RATE payload; the rate travels in millihertz so 29.97 fps is exact enough."""
    return struct.pack("<II", round(rate_hz * 1000), pulse_width_us)


def unpack_rate(data: bytes) -> tuple[int, int]:
    """(rate millihertz, pulse width microseconds) from a SET_RATE payload."""
    rate_mhz, width_us = struct.unpack("<II", bytes(data))
    return rate_mhz, width_us


def pack_fire(n_pulses: int) -> bytes:
    return struct.pack("<I", n_pulses)


def unpack_fire(data: bytes) -> int:
    (n_pulses,) = struct.unpack("<I", bytes(data))
    return int(n_pulses)
