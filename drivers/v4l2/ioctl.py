"""The few V4L2 ioctls the backend needs to enumerate a device: capability and modes.

OpenCV opens and streams the device but cannot list its formats, so the list comes from
``VIDIOC_QUERYCAP``, ``VIDIOC_ENUM_FMT``, ``VIDIOC_ENUM_FRAMESIZES`` and
``VIDIOC_ENUM_FRAMEINTERVALS`` (struct layouts from ``linux/videodev2.h``).  Packing and
unpacking are separate from the ``ioctl`` call so they are testable without a device.
"""

from __future__ import annotations

import errno
import fcntl
import os
import struct
from dataclasses import dataclass
from pathlib import Path

from drivers.v4l2.negotiation import SizeCaps, Span

BUF_TYPE_VIDEO_CAPTURE = 1
CAP_VIDEO_CAPTURE = 0x0000_0001
CAP_STREAMING = 0x0400_0000
CAP_DEVICE_CAPS = 0x8000_0000
_DISCRETE, _CONTINUOUS, _STEPWISE = 1, 2, 3

_FMTDESC = struct.Struct("=III32sII12x")  # index, type, flags, description, pixelformat, mbus
_FRMSIZE = struct.Struct("=III6I8x")  # index, pixel_format, type, union (6 u32), reserved
_FRMIVAL = struct.Struct("=IIIII6I8x")  # index, pixel_format, width, height, type, union
_CAPABILITY = struct.Struct("=16s32s32sIII12x")


def _iowr(nr: int, size: int) -> int:
    """``_IOWR('V', nr, size)`` of the kernel's ioctl encoding."""
    return (3 << 30) | (size << 16) | (ord("V") << 8) | nr


def _ior(nr: int, size: int) -> int:
    return (2 << 30) | (size << 16) | (ord("V") << 8) | nr


VIDIOC_QUERYCAP = _ior(0, _CAPABILITY.size)
VIDIOC_ENUM_FMT = _iowr(2, _FMTDESC.size)
VIDIOC_ENUM_FRAMESIZES = _iowr(74, _FRMSIZE.size)
VIDIOC_ENUM_FRAMEINTERVALS = _iowr(75, _FRMIVAL.size)


def fourcc_to_str(code: int) -> str:
    return code.to_bytes(4, "little").decode("ascii", "replace").rstrip("\0 ")


def str_to_fourcc(text: str) -> int:
    return int.from_bytes(text.ljust(4).encode("ascii")[:4], "little")


@dataclass(frozen=True)
class Capability:
    driver: str
    card: str
    bus_info: str
    capabilities: int

    @property
    def can_capture(self) -> bool:
        return bool(self.capabilities & CAP_VIDEO_CAPTURE)


def unpack_capability(raw: bytes) -> Capability:
    driver, card, bus, _version, caps, device_caps = _CAPABILITY.unpack(raw)
    effective = device_caps if caps & CAP_DEVICE_CAPS else caps

    def text(b: bytes) -> str:
        return b.split(b"\0", 1)[0].decode("utf-8", "replace")

    return Capability(text(driver), text(card), text(bus), effective)


def unpack_frame_size(raw: bytes) -> tuple[Span, Span] | None:
    """(width span, height span) of one VIDIOC_ENUM_FRAMESIZES answer."""
    _index, _fmt, kind, *u = _FRMSIZE.unpack(raw)
    if kind == _DISCRETE:
        return Span.single(u[0]), Span.single(u[1])
    if kind in (_STEPWISE, _CONTINUOUS):
        min_w, max_w, step_w, min_h, max_h, step_h = u
        return Span(min_w, max_w, max(1, step_w)), Span(min_h, max_h, max(1, step_h))
    return None


def unpack_frame_interval(raw: bytes) -> tuple[float, ...] | tuple[float, float, str]:
    """Discrete answer: ``(fps,)``; stepwise/continuous: ``(lowest fps, highest fps, "range")``."""
    _index, _fmt, _w, _h, kind, *u = _FRMIVAL.unpack(raw)
    if kind == _DISCRETE:
        num, den = u[0], u[1]
        return (den / num,) if num else ()
    min_num, min_den, max_num, max_den = u[0], u[1], u[2], u[3]
    fastest = min_den / min_num if min_num else 0.0  # the shortest interval is the highest fps
    slowest = max_den / max_num if max_num else 0.0
    return (slowest, fastest, "range")


def _ioctl(fd: int, request: int, packed: bytes) -> bytes | None:
    buf = bytearray(packed)
    try:
        fcntl.ioctl(fd, request, buf, True)
    except OSError as exc:
        if exc.errno == errno.EINVAL:  # the end of an enumeration
            return None
        raise
    return bytes(buf)


def query_capability(fd: int) -> Capability:
    raw = _ioctl(fd, VIDIOC_QUERYCAP, bytes(_CAPABILITY.size))
    if raw is None:
        raise OSError(errno.ENOTTY, "not a V4L2 device")
    return unpack_capability(raw)


def enumerate_modes(fd: int, limit: int = 256) -> list[SizeCaps]:
    """Every (pixel format, size, frame rates) the capture device offers."""
    out: list[SizeCaps] = []
    for fmt_index in range(limit):
        raw = _ioctl(
            fd, VIDIOC_ENUM_FMT, _FMTDESC.pack(fmt_index, BUF_TYPE_VIDEO_CAPTURE, 0, b"", 0, 0)
        )
        if raw is None:
            break
        pixelformat = _FMTDESC.unpack(raw)[4]
        fourcc = fourcc_to_str(pixelformat)
        for size_index in range(limit):
            raw = _ioctl(
                fd,
                VIDIOC_ENUM_FRAMESIZES,
                _FRMSIZE.pack(size_index, pixelformat, 0, 0, 0, 0, 0, 0, 0),
            )
            if raw is None:
                break
            spans = unpack_frame_size(raw)
            if spans is None:
                continue
            width, height = spans
            # a stepwise size range is asked for its rates at its largest size: the
            # slowest, so the negotiated rate holds over the whole range
            rates: list[float] = []
            fps_range: tuple[float, float] | None = None
            for ival_index in range(limit):
                raw = _ioctl(
                    fd,
                    VIDIOC_ENUM_FRAMEINTERVALS,
                    _FRMIVAL.pack(
                        ival_index, pixelformat, width.maximum, height.maximum, 0, 0, 0, 0, 0, 0, 0
                    ),
                )
                if raw is None:
                    break
                answer = unpack_frame_interval(raw)
                if len(answer) == 3:
                    fps_range = (float(answer[0]), float(answer[1]))
                    break
                rates.extend(float(a) for a in answer)
            out.append(SizeCaps(fourcc, width, height, tuple(sorted(set(rates))), fps_range))
    return out


def open_device(path: Path) -> int:
    """A non-blocking read-write fd on the device node (close it with ``os.close``)."""
    return os.open(path, os.O_RDWR | os.O_NONBLOCK)
