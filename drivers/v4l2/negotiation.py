"""Choosing a V4L2 capture mode (pixel format, size, frame rate): a pure function.

A device offers, per pixel format, frame sizes (discrete, or a stepwise range) and per
size frame intervals (discrete, or a range).  The rig needs the exact image size its
calibration was made at, at least the capture frame rate, and prefers formats that need
no lossy decoding.  :func:`negotiate` picks the mode or says why none fits.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

PREFERRED_FORMATS: tuple[str, ...] = ("GREY", "Y800", "YUYV", "UYVY", "RGB3", "BGR3", "MJPG")
"""Uncompressed first; MJPG last (CPU to decode, JPEG artefacts on silhouettes)."""


@dataclass(frozen=True)
class Span:
    """Integers ``minimum, minimum + step, ..., maximum`` (a discrete value: min == max)."""

    minimum: int
    maximum: int
    step: int = 1

    def contains(self, value: int) -> bool:
        if not self.minimum <= value <= self.maximum:
            return False
        return self.step <= 1 or (value - self.minimum) % self.step == 0

    @classmethod
    def single(cls, value: int) -> Span:
        return cls(value, value, 1)


@dataclass(frozen=True)
class SizeCaps:
    """One frame-size entry of one pixel format, with its frame rates.

    fps : the discrete rates offered at this size
    fps_range : (lowest, highest) for a device that takes any interval in a range
    """

    fourcc: str
    width: Span
    height: Span
    fps: tuple[float, ...] = ()
    fps_range: tuple[float, float] | None = None


@dataclass(frozen=True)
class V4l2Mode:
    fourcc: str
    width: int
    height: int
    fps: float


@dataclass(frozen=True)
class ModeRequest:
    width: int
    height: int
    fps: float
    formats: tuple[str, ...] = PREFERRED_FORMATS
    """Acceptable pixel formats, most preferred first."""


class NegotiationError(ValueError):
    """No mode of the device meets the request; the message lists what it offers."""


def _rate_for(caps: SizeCaps, wanted: float) -> float | None:
    """The lowest offered rate >= ``wanted`` (a range gives ``wanted`` itself)."""
    if caps.fps_range is not None:
        low, high = caps.fps_range
        if high >= wanted:
            return max(low, wanted)
    above = [f for f in caps.fps if f >= wanted - 1e-6]
    return min(above) if above else None


def negotiate(offered: Sequence[SizeCaps], request: ModeRequest) -> V4l2Mode:
    """The mode to capture with.

    Exact size (a calibration holds only at its own size), frame rate at least the
    request's (the lowest such: less bandwidth, longer possible exposure), and among
    those the most preferred pixel format.
    """
    rank = {fourcc: i for i, fourcc in enumerate(request.formats)}
    candidates: list[tuple[int, float, V4l2Mode]] = []
    sized: list[SizeCaps] = []
    for caps in offered:
        if caps.fourcc not in rank:
            continue
        if not (caps.width.contains(request.width) and caps.height.contains(request.height)):
            continue
        sized.append(caps)
        rate = _rate_for(caps, request.fps)
        if rate is not None:
            mode = V4l2Mode(caps.fourcc, request.width, request.height, rate)
            candidates.append((rank[caps.fourcc], rate, mode))
    if candidates:
        return min(candidates, key=lambda c: (c[0], c[1]))[2]
    size = f"{request.width}x{request.height}"
    if sized:
        best = max(
            max(c.fps, default=0.0) if c.fps_range is None else c.fps_range[1] for c in sized
        )
        raise NegotiationError(
            f"the device delivers {size} at most at {best:g} fps, below the requested "
            f"{request.fps:g} fps; lower the rig's trigger.fps or use a smaller size"
        )
    formats = sorted({c.fourcc for c in offered})
    usable = [c for c in offered if c.fourcc in rank]
    sizes = sorted(
        {(c.width.minimum, c.height.minimum) for c in usable if c.width.minimum == c.width.maximum}
    )
    listed = ", ".join(f"{w}x{h}" for w, h in sizes) or "none with a usable pixel format"
    raise NegotiationError(
        f"the device offers no {size} mode in {', '.join(request.formats)} (its formats: "
        f"{', '.join(formats) or 'none'}; sizes: {listed}); set the rig config's width and "
        "height to a size the device offers and recalibrate"
    )
