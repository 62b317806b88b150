"""What the GenICam backends (pylon and GenTL) share: a device found by serial number, and
the SFNC trigger sources that say which trigger modes it supports."""

from __future__ import annotations

import abc
import dataclasses
from typing import TYPE_CHECKING, ClassVar, Generic, Protocol, TypeVar

from drivers.base import (
    Camera,
    CameraInfo,
    CameraNotFoundError,
    TriggerMode,
    UnsupportedFeatureError,
)
from drivers.genicam.pixels import PixelFormatError, device_pixel_format
from drivers.registry import RigOptions
from drivers.trigger.action import ActionKeys, parse_action_device

if TYPE_CHECKING:
    from drivers.config import CameraConfig, RigConfig


class KeyedOptions(Protocol):
    """Backend options (a frozen dataclass) that carry the keys of ACTION mode."""

    @property
    def action_keys(self) -> ActionKeys: ...


OptionsT = TypeVar("OptionsT", bound=KeyedOptions)


class SerialNumberCamera(Camera, Generic[OptionsT]):
    """A GenICam camera found by serial number.

    width, height : the image size the rig config calibrates; the backend sets it as the
                    sensor ROI on open, unless ``None``
    options : the backend's options (``_default_options()`` when None)
    """

    kind: ClassVar[str]
    """What the backend's cameras are called in messages ("a pylon camera")."""

    def __init__(
        self,
        camera_id: str,
        serial: str,
        *,
        width: int | None = None,
        height: int | None = None,
        options: OptionsT | None = None,
    ) -> None:
        super().__init__(camera_id)
        self.serial = serial
        self.options: OptionsT = options if options is not None else self._default_options()
        self._size = (width, height) if width and height else None
        self._info = CameraInfo(
            camera_id, self.backend, serial=serial, width=width or 0, height=height or 0
        )
        self._tick_ns = 1.0
        """Nanoseconds per device timestamp tick (``GevTimestampTickFrequency``)."""

        self._setup()

    @classmethod
    def from_config(cls, config: CameraConfig, rig: RigConfig, options: RigOptions) -> Camera:
        """The rig config's camera (the backend's ``register_backend`` factory), with the rig's
        action keys when the rig triggers by action command."""
        own = options.for_backend(cls.backend, cls._default_options())
        if not config.serial:
            raise CameraNotFoundError(
                config.id,
                f"a {cls.kind} camera needs its serial number in the rig config (serial: ...)",
            )
        if rig.trigger.source == "action":
            keys, _ = parse_action_device(rig.trigger.device)
            # (mypy cannot tell that the protocol-bound options are dataclasses)
            own = dataclasses.replace(own, action_keys=keys)  # type: ignore[type-var]
        return cls(config.id, config.serial, width=config.width, height=config.height, options=own)

    @classmethod
    @abc.abstractmethod
    def _default_options(cls) -> OptionsT: ...

    def _setup(self) -> None:
        """The backend's own per-camera state, set up at the end of ``__init__``."""

    def info(self) -> CameraInfo:
        return self._info

    def _device_pixel_format(self, wanted: str, offered: tuple[str, ...]) -> str:
        """The device's name for the pixel format ``wanted`` (``CameraSettings.pixel_format``)
        among the ``PixelFormat`` symbolics it ``offered``."""
        try:
            return device_pixel_format(wanted, offered)
        except PixelFormatError as exc:
            raise UnsupportedFeatureError(self.camera_id, str(exc)) from None


def trigger_modes(
    sources: tuple[str, ...],
    trigger_line: str,
    *,
    software_command: bool = True,
    action_keys: bool = True,
) -> frozenset[TriggerMode]:
    """The modes a device supports, from its ``TriggerSource`` symbolics (empty: it cannot be
    triggered, only run free). software_command : it has ``TriggerSoftware``; action_keys :
    it has ``ActionDeviceKey``."""
    modes = {TriggerMode.FREE_RUN}
    if "Software" in sources and software_command:
        modes.add(TriggerMode.SOFTWARE)
    if trigger_line in sources:
        modes.add(TriggerMode.HARDWARE)
    if "Action1" in sources and action_keys:
        modes.add(TriggerMode.ACTION)
    return frozenset(modes)
