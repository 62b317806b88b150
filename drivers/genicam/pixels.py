"""GenICam pixel formats -> the rig's 8-bit RGB / mono images, in one copy.

A camera buffer belongs to the driver's pool and is requeued as soon as the frame is
decoded, so the decoded image must own its memory.  Every path below reads the buffer
once and writes the output once: that is the single copy the capture path allows.

Names are the GenICam PFNC ones (``RGB8``, ``BayerRG8``) and Basler's older aliases
(``RGB8Packed``); :data:`SUPPORTED_PIXEL_FORMATS` lists them all.
"""

from __future__ import annotations

import cv2
import numpy as np

# GenICam names the colour of the top-left 2x2 cell; OpenCV names the one at (1, 1).
_BAYER_CODES = {
    "BayerRG8": cv2.COLOR_BayerBG2RGB,
    "BayerBG8": cv2.COLOR_BayerRG2RGB,
    "BayerGR8": cv2.COLOR_BayerGB2RGB,
    "BayerGB8": cv2.COLOR_BayerGR2RGB,
}
_CHANNELS = {
    "Mono8": 1,
    "RGB8": 3,
    "RGB8Packed": 3,
    "BGR8": 3,
    "BGR8Packed": 3,
    "RGBa8": 4,
    "RGBA8": 4,
    "BGRa8": 4,
    "BGRA8Packed": 4,
    **{name: 1 for name in _BAYER_CODES},
}
SUPPORTED_PIXEL_FORMATS: tuple[str, ...] = tuple(_CHANNELS)

# the rig-level names a CameraSettings.pixel_format may use, per device naming scheme
_PFNC_TO_BASLER = {"RGB8": "RGB8Packed", "BGR8": "BGR8Packed", "BGRa8": "BGRA8Packed"}


class PixelFormatError(ValueError):
    """A buffer whose pixel format or size the decoder cannot handle."""


def device_pixel_format(requested: str, available: tuple[str, ...]) -> str:
    """The device's own name for ``requested`` (``RGB8`` is ``RGB8Packed`` on older Baslers).

    Raises :class:`PixelFormatError` naming the formats the device offers.
    """
    if requested in available:
        return requested
    alias = _PFNC_TO_BASLER.get(requested)
    if alias is not None and alias in available:
        return alias
    for pfnc, basler in _PFNC_TO_BASLER.items():
        if requested == basler and pfnc in available:
            return pfnc
    raise PixelFormatError(
        f"pixel format {requested!r} is not offered by the device; it offers {', '.join(available)}"
    )


def decode(buffer: np.ndarray, width: int, height: int, pixel_format: str) -> np.ndarray:
    """Decode one camera buffer into an image that owns its memory.

    buffer : (N,) or (height, width[, channels]) uint8, a view into the driver's buffer
    returns : (height, width) uint8 for mono formats, (height, width, 3) uint8 RGB otherwise
    """
    channels = _CHANNELS.get(pixel_format)
    if channels is None:
        raise PixelFormatError(
            f"pixel format {pixel_format!r} cannot be decoded; configure one of "
            f"{', '.join(SUPPORTED_PIXEL_FORMATS)}"
        )
    expected = width * height * channels
    flat = np.asarray(buffer).reshape(-1)
    if flat.dtype != np.uint8 or flat.size < expected:
        raise PixelFormatError(
            f"{pixel_format} buffer of {flat.size} {flat.dtype} values is too small for "
            f"{width}x{height}x{channels}"
        )
    shape = (height, width) if channels == 1 else (height, width, channels)
    view = flat[:expected].reshape(shape)
    if pixel_format in _BAYER_CODES:
        return cv2.cvtColor(view, _BAYER_CODES[pixel_format])
    if pixel_format.startswith("BGR"):
        code = cv2.COLOR_BGRA2RGB if channels == 4 else cv2.COLOR_BGR2RGB
        return cv2.cvtColor(view, code)
    if channels == 4:
        return cv2.cvtColor(view, cv2.COLOR_RGBA2RGB)
    return view.copy()
