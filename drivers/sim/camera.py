"""The simulated camera: renders the shared :class:`SimScene` on each trigger, with faults."""

from __future__ import annotations

import queue
import threading
import weakref
from dataclasses import dataclass

import numpy as np

from drivers.base import (
    Camera,
    CameraDisconnectedError,
    CameraInfo,
    CameraSettings,
    CameraTimeoutError,
    Frame,
    GroundTruth,
    TriggerMode,
)
from drivers.config import CameraConfig, RigConfig
from drivers.registry import RigOptions, register_backend
from drivers.sim.faults import FaultConfig
from drivers.sim.scene import SimOptions, SimScene

_EPOCH_NS = 1_700_000_000_000_000_000  # device clocks start at an arbitrary epoch
_SCENES: weakref.WeakValueDictionary[tuple[int, str], SimScene] = weakref.WeakValueDictionary()
_SCENES_LOCK = threading.Lock()


@dataclass(frozen=True)
class _Exposure:
    trigger_index: int
    frame_id: int
    timestamp_ns: int
    corrupt: bool


class SimCamera(Camera):
    """A camera of the simulated rig.

    Faults from ``SimOptions.faults``: a dropped frame is exposed (its frame id is used)
    but never delivered; a missed trigger is not exposed at all; a disconnected camera
    raises :class:`CameraDisconnectedError` from the given trigger on.
    """

    backend = "sim"

    def __init__(self, config: CameraConfig, scene: SimScene) -> None:
        super().__init__(config.id)
        self.config = config
        self.scene = scene
        self.index = scene.camera_index[config.id]
        self._pending: queue.Queue[_Exposure] = queue.Queue()
        self._exposures = 0
        self._next_trigger = 0
        self._gone = False

    def info(self) -> CameraInfo:
        return CameraInfo(
            camera_id=self.camera_id,
            backend=self.backend,
            model=self.config.model or "STC simulated camera",
            serial=self.config.serial or f"SIM-{self.index:04d}",
            width=self.config.width,
            height=self.config.height,
            trigger_modes=frozenset({TriggerMode.SOFTWARE, TriggerMode.FREE_RUN}),
        )

    @property
    def faults(self) -> FaultConfig:
        return self.scene.options.faults

    def _do_open(self) -> None:
        self._pending = queue.Queue()
        self._gone = False

    def _do_configure(self, settings: CameraSettings) -> None:
        if settings.roi is not None or settings.pixel_format not in (None, "RGB8"):
            super()._do_configure(settings)

    def _do_expect_trigger_rate(self, fps: float) -> None:
        self.scene.fps = fps

    def _do_arm(self, mode: TriggerMode) -> None:
        # every arming starts a take: trigger 0 is the start of the motion
        self._pending = queue.Queue()
        self._next_trigger = 0

    def _do_trigger(self) -> None:
        self._expose(self._next_trigger)
        self._next_trigger += 1

    def _expose(self, trigger_index: int) -> None:
        faults = self.faults
        cut = faults.disconnect_at.get(self.camera_id)
        if cut is not None and trigger_index >= cut:
            self._gone = True
            return
        rng = faults.rng(self.scene.options.seed, self.index, trigger_index)
        if rng.random() < faults.missed_trigger_rate:
            return
        frame_id = self._exposures
        self._exposures += 1
        if rng.random() < faults.drop_rate:
            return
        period_ns = 1e9 / self.scene.fps
        jitter = rng.normal(0.0, faults.trigger_jitter_ns) if faults.trigger_jitter_ns else 0.0
        stamp = (
            _EPOCH_NS
            + round(trigger_index * period_ns + jitter)
            + faults.timestamp_skew_ns.get(self.camera_id, 0)
        )
        corrupt = (self.camera_id, trigger_index) in faults.corrupt
        self._pending.put(_Exposure(trigger_index, frame_id, int(stamp), corrupt))

    def _do_grab(self, timeout_s: float) -> Frame:
        if self.trigger_mode is TriggerMode.FREE_RUN and self._pending.empty() and not self._gone:
            self._do_trigger()
        if self._gone:
            raise CameraDisconnectedError(
                self.camera_id, "simulated disconnect; reopen the camera to reconnect"
            )
        try:
            # the simulator knows when nothing is in flight, so it reports the timeout at once
            exposure = self._pending.get_nowait()
        except queue.Empty:
            raise CameraTimeoutError(
                self.camera_id,
                f"no frame within {timeout_s:.2f} s (missed trigger or lost transfer); "
                "check the trigger cabling and the link bandwidth",
            ) from None
        image = self.scene.images(exposure.trigger_index)[self.camera_id]
        if exposure.corrupt:
            rng = self.faults.rng(self.scene.options.seed, self.index, exposure.trigger_index)
            image = self.faults.corrupt_image(image, rng)
        return Frame(
            image=image,
            camera_id=self.camera_id,
            frame_id=exposure.frame_id,
            trigger_index=exposure.trigger_index,
            timestamp_ns=exposure.timestamp_ns,
        )

    def _do_close(self) -> None:
        self._pending = queue.Queue()

    def clean_plate(self) -> np.ndarray | None:
        return self.scene.clean_plate(self.camera_id)

    def ground_truth(self, trigger_index: int) -> GroundTruth | None:
        return self.scene.ground_truth(trigger_index)

    def _do_prepare_take(self, action: str) -> None:
        # the body performs the take's action (a BVH take's action is only its label)
        options = self.scene.options
        if options.bvh is None and action != options.action:
            self.scene = shared_scene(self.scene.rig, options.model_copy(update={"action": action}))


def shared_scene(rig: RigConfig, options: SimOptions) -> SimScene:
    """The one scene of a rig config and options (the cameras of a rig share it)."""
    key = (id(rig), options.model_dump_json())
    with _SCENES_LOCK:
        scene = _SCENES.get(key)
        if scene is None or scene.rig is not rig:
            scene = SimScene(rig, options)
            _SCENES[key] = scene
        return scene


def _factory(config: CameraConfig, rig: RigConfig, options: RigOptions) -> Camera:
    return SimCamera(config, shared_scene(rig, options.for_backend("sim", SimOptions())))


register_backend("sim", _factory)
