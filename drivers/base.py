"""Camera hardware layer: the abstract camera, frames, trigger modes and typed errors.

The base class owns the public verbs (``open``, ``configure``, ``arm``, ``trigger``,
``grab``, ``close``) and checks the camera's state before calling a backend hook
(``_do_open``, ``_do_configure``, ...).  Backends implement only the hooks; they never
need to re-check state, and every backend fails the same way for the same misuse.

Nothing here imports ``stc_service``: the drivers package is usable on its own.
"""

from __future__ import annotations

import abc
import enum
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np


class TriggerMode(enum.Enum):
    """How a camera starts an exposure."""

    FREE_RUN = "free_run"
    """Continuous acquisition at the camera's own frame rate."""
    SOFTWARE = "software"
    """One exposure per :meth:`Camera.trigger` call."""
    HARDWARE = "hardware"
    """One exposure per edge on a trigger input line (a trigger box, another camera)."""
    ACTION = "action"
    """One exposure per GenICam action command broadcast on the network (GigE rigs)."""


class CameraState(enum.Enum):
    CLOSED = "closed"
    OPEN = "open"
    ARMED = "armed"
    DISCONNECTED = "disconnected"


class CameraError(RuntimeError):
    """Base of every error a camera raises; the message says what to do about it."""

    def __init__(self, camera_id: str, message: str) -> None:
        super().__init__(f"camera {camera_id}: {message}")
        self.camera_id = camera_id


class CameraNotFoundError(CameraError):
    """The device named in the rig config is not visible to its backend."""


class CameraTimeoutError(CameraError):
    """No frame arrived within the timeout (missed trigger, cable, exposure too long)."""


class CameraDisconnectedError(CameraError):
    """The device went away (unplugged, powered off, link lost)."""


class IncompatibleStateError(CameraError):
    """A verb was called in a state that does not allow it (e.g. grab before arm)."""


class UnsupportedFeatureError(CameraError):
    """The device lacks a feature the caller asked for (e.g. hardware trigger on a webcam)."""


@dataclass(frozen=True)
class Roi:
    """Region of interest in sensor pixels."""

    x: int
    y: int
    width: int
    height: int


@dataclass(frozen=True)
class CameraSettings:
    """Acquisition settings applied by :meth:`Camera.configure`.

    ``None`` leaves a setting as the device has it.
    """

    exposure_us: float | None = None
    gain_db: float | None = None
    pixel_format: str | None = None  # "Mono8" | "RGB8" | "BGR8" ...
    roi: Roi | None = None


@dataclass(frozen=True)
class CameraInfo:
    """What a backend knows about a device."""

    camera_id: str
    backend: str
    model: str = ""
    serial: str = ""
    width: int = 0
    height: int = 0
    trigger_modes: frozenset[TriggerMode] = frozenset()


@dataclass(frozen=True)
class DeviceInfo:
    """One device a backend can open (``stc rig list``); ``serial`` is what the rig YAML
    names it by."""

    backend: str
    serial: str
    model: str
    vendor: str = ""
    name: str = ""
    """Friendly name, or the device node for V4L2 (``/dev/video0``)."""
    transport: str = ""
    """pylon device class, GenTL transport type, ``v4l2`` or ``usb``."""
    accessible: bool = True
    """False when the device is visible but cannot be opened (in use, no permission)."""


@dataclass
class Frame:
    """One image from one camera.

    image : (H, W) or (H, W, 3) uint8, RGB channel order
    timestamp_ns : device (or host, where the device has none) time of exposure start
    """

    image: np.ndarray
    camera_id: str
    frame_id: int
    trigger_index: int
    timestamp_ns: int
    meta: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class GroundTruth:
    """What a simulated source knows about the scene at one trigger.

    joints : (J, 3) float, world metres, in the order of ``joint_names``
    vertices : (V, 3) float32, faces : (F, 3) int32 — the posed body mesh, world metres
    """

    joint_names: tuple[str, ...]
    joints: np.ndarray
    vertices: np.ndarray
    faces: np.ndarray
    time_s: float


class Camera(abc.ABC):
    """A camera of the rig. Subclasses implement the ``_do_*`` hooks only.

    State machine::

        CLOSED --open--> OPEN --arm--> ARMED --disarm--> OPEN --close--> CLOSED
        any state --(device lost)--> DISCONNECTED --close--> CLOSED
    """

    backend: str = "abstract"
    buffered_grab: bool = False
    """``grab`` only takes a frame the driver's own threads have already received (or waits
    for one): no work worth a thread of its own, so the rig collects these cameras one after
    another against one deadline instead of on its grab threads."""

    def __init__(self, camera_id: str) -> None:
        self.camera_id = camera_id
        self._state = CameraState.CLOSED
        self._trigger_mode: TriggerMode | None = None
        self._settings = CameraSettings()
        self._lock = threading.RLock()
        self.frames_grabbed = 0
        self.frames_dropped = 0
        self.last_frame_ns: int | None = None

    # --- state -----------------------------------------------------------------
    @property
    def state(self) -> CameraState:
        return self._state

    @property
    def trigger_mode(self) -> TriggerMode | None:
        return self._trigger_mode

    @property
    def settings(self) -> CameraSettings:
        return self._settings

    def _require(self, *allowed: CameraState, verb: str) -> None:
        if self._state is CameraState.DISCONNECTED:
            raise CameraDisconnectedError(
                self.camera_id,
                f"cannot {verb}: the device is disconnected; check its cable and power, "
                "then close() and open() it again",
            )
        if self._state not in allowed:
            names = " or ".join(s.value for s in allowed)
            raise IncompatibleStateError(
                self.camera_id,
                f"cannot {verb} while {self._state.value}; the camera must be {names}",
            )

    def _mark_disconnected(self) -> None:
        self._state = CameraState.DISCONNECTED

    # --- public verbs ------------------------------------------------------------
    def open(self) -> None:
        with self._lock:
            self._require(CameraState.CLOSED, verb="open")
            self._do_open()
            self._state = CameraState.OPEN

    def configure(self, settings: CameraSettings) -> None:
        with self._lock:
            self._require(CameraState.OPEN, verb="configure")
            if settings.exposure_us is not None and settings.exposure_us <= 0:
                raise ValueError(f"camera {self.camera_id}: exposure_us must be > 0")
            if settings.roi is not None and (settings.roi.width <= 0 or settings.roi.height <= 0):
                raise ValueError(f"camera {self.camera_id}: ROI width and height must be > 0")
            self._do_configure(settings)
            self._settings = settings

    def expect_trigger_rate(self, fps: float) -> None:
        """Tell the camera the rate it will be triggered at (before ``arm``).

        Real backends may raise their acquisition frame-rate limit; the simulator uses it
        as the clock of its scene and its device timestamps.
        """
        with self._lock:
            self._require(CameraState.OPEN, verb="set the trigger rate")
            if not fps > 0:
                raise ValueError(f"camera {self.camera_id}: trigger rate must be > 0")
            self._do_expect_trigger_rate(fps)

    def prepare_take(self, action: str) -> None:
        """Get ready for the next take, labelled ``action`` (between takes, not while armed).

        A real camera has nothing to do (the action is only the take's label); the
        simulator makes its body perform that motion.
        """
        with self._lock:
            if self._state is CameraState.ARMED:
                raise IncompatibleStateError(
                    self.camera_id, "cannot prepare a take while armed; disarm() first"
                )
            self._do_prepare_take(action)

    def arm(self, mode: TriggerMode) -> None:
        with self._lock:
            self._require(CameraState.OPEN, verb="arm")
            if mode not in self.info().trigger_modes:
                supported = ", ".join(sorted(m.value for m in self.info().trigger_modes))
                raise UnsupportedFeatureError(
                    self.camera_id,
                    f"trigger mode {mode.value!r} is not supported; supported: {supported}",
                )
            self._do_arm(mode)
            self._trigger_mode = mode
            self._state = CameraState.ARMED

    def trigger(self) -> None:
        """Fire one software trigger."""
        with self._lock:
            self._require(CameraState.ARMED, verb="trigger")
            if self._trigger_mode is not TriggerMode.SOFTWARE:
                mode = self._trigger_mode.value if self._trigger_mode else "none"
                raise IncompatibleStateError(
                    self.camera_id,
                    f"software trigger while armed for {mode!r}; arm(TriggerMode.SOFTWARE) first",
                )
            self._do_trigger()

    def grab(self, timeout_s: float = 1.0) -> Frame:
        """Return the next frame; raises :class:`CameraTimeoutError` when none arrives."""
        self._require(CameraState.ARMED, verb="grab")
        try:
            frame = self._do_grab(timeout_s)
        except CameraDisconnectedError:
            self._mark_disconnected()
            raise
        except CameraTimeoutError:
            self.frames_dropped += 1
            raise
        self.frames_grabbed += 1
        self.last_frame_ns = frame.timestamp_ns
        return frame

    def disarm(self) -> None:
        with self._lock:
            self._require(CameraState.ARMED, verb="disarm")
            self._do_disarm()
            self._trigger_mode = None
            self._state = CameraState.OPEN

    def close(self) -> None:
        """Close the camera; safe to call in any state, including after a disconnect."""
        with self._lock:
            if self._state is CameraState.CLOSED:
                return
            try:
                if self._state is CameraState.ARMED:
                    self._do_disarm()
                self._do_close()
            finally:
                self._trigger_mode = None
                self._state = CameraState.CLOSED

    def __enter__(self) -> Camera:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- optional capabilities ---------------------------------------------------
    def clean_plate(self) -> np.ndarray | None:
        """A background image of the empty studio, where the backend has one (sim, replay).

        Real cameras return None: their plate is recorded by a capture of the empty studio.
        """
        return None

    def ground_truth(self, trigger_index: int) -> GroundTruth | None:
        """The true scene at a trigger, for simulated sources only."""
        return None

    # --- backend hooks ---------------------------------------------------------
    @abc.abstractmethod
    def info(self) -> CameraInfo: ...

    @abc.abstractmethod
    def _do_open(self) -> None: ...

    def _do_configure(self, settings: CameraSettings) -> None:
        if settings.pixel_format is not None or settings.roi is not None:
            raise UnsupportedFeatureError(
                self.camera_id, f"backend {self.backend!r} cannot change pixel format or ROI"
            )

    def _do_expect_trigger_rate(self, fps: float) -> None:
        return None

    def _do_prepare_take(self, action: str) -> None:
        return None

    @abc.abstractmethod
    def _do_arm(self, mode: TriggerMode) -> None: ...

    def _do_trigger(self) -> None:
        raise UnsupportedFeatureError(self.camera_id, "software trigger is not supported")

    @abc.abstractmethod
    def _do_grab(self, timeout_s: float) -> Frame: ...

    def _do_disarm(self) -> None:
        return None

    @abc.abstractmethod
    def _do_close(self) -> None: ...


class Trigger(abc.ABC):
    """A synchronisation source that starts one exposure on every armed camera per ``fire``.

    ``camera_mode`` is the trigger mode the cameras must be armed with for this source
    (software fan-out: SOFTWARE; a trigger box: HARDWARE; GigE action commands: ACTION).
    """

    camera_mode: TriggerMode = TriggerMode.SOFTWARE

    def __init__(self) -> None:
        self.fired = 0

    def arm(self, cameras: Sequence[Camera]) -> None:
        """Prepare the source for these (already armed) cameras; trigger indices restart at 0."""
        self._cameras = list(cameras)
        self.fired = 0
        self._do_arm(self._cameras)

    def fire(self) -> int:
        """Fire one trigger on every camera; returns the trigger index (0-based)."""
        index = self.fired
        self._do_fire(index)
        self.fired += 1
        return index

    def close(self) -> None:
        return None

    def _do_arm(self, cameras: list[Camera]) -> None:
        return None

    @abc.abstractmethod
    def _do_fire(self, index: int) -> None: ...
