"""Replay: serve a recorded capture directory as if it were a live rig.

Each trigger k serves the k-th recorded frame set's images (``drivers.recording`` owns the
layout) with the frame id and device timestamp its index recorded; a view that was missing when the
capture was recorded is missing again (the grab times out), so a replayed capture yields
the same frame sets as the live one did.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from drivers.base import (
    Camera,
    CameraInfo,
    CameraNotFoundError,
    CameraTimeoutError,
    Frame,
    TriggerMode,
)
from drivers.config import CameraConfig, RigConfig
from drivers.recording import CaptureFormatError, CaptureLayout, read_image, read_index
from drivers.registry import RigOptions, register_backend


@dataclass(frozen=True)
class RecordedView:
    frame_id: int
    timestamp_ns: int


@dataclass(frozen=True)
class RecordedCapture:
    """What replay serves of a recorded capture: its frame sets and the views in each."""

    layout: CaptureLayout
    fps: float
    frame_indices: tuple[int, ...]
    views: dict[int, dict[str, RecordedView]]


@lru_cache(maxsize=8)
def _recorded(root: Path, index_mtime_ns: int) -> RecordedCapture:
    index = read_index(root)
    views = {
        k: {cam: RecordedView(fid, stamp) for cam, (fid, stamp) in by_cam.items()}
        for k, by_cam in index.views().items()
    }
    return RecordedCapture(CaptureLayout(root), index.fps, index.frame_indices, views)


def recorded_capture(capture_dir: Path) -> RecordedCapture:
    """The index of ``capture_dir`` (read again whenever it changed on disk)."""
    root = Path(capture_dir).resolve()
    return _recorded(root, CaptureLayout(root).index_mtime_ns())


class ReplayCamera(Camera):
    """One camera of a recorded capture."""

    backend = "replay"

    def __init__(self, config: CameraConfig, capture_dir: Path) -> None:
        super().__init__(config.id)
        self.config = config
        self.capture_dir = Path(capture_dir)
        self._capture: RecordedCapture | None = None
        self._pending: list[int] = []
        self._next = 0
        self._lock_pending = threading.Lock()

    def info(self) -> CameraInfo:
        return CameraInfo(
            camera_id=self.camera_id,
            backend=self.backend,
            model="replay",
            serial=self.config.serial or "",
            width=self.config.width,
            height=self.config.height,
            trigger_modes=frozenset({TriggerMode.SOFTWARE, TriggerMode.FREE_RUN}),
        )

    @property
    def recorded(self) -> RecordedCapture:
        if self._capture is None:
            raise CameraNotFoundError(self.camera_id, "open the camera first")
        return self._capture

    def _do_open(self) -> None:
        try:
            self._capture = recorded_capture(self.capture_dir)
        except CaptureFormatError as exc:
            raise CameraNotFoundError(self.camera_id, str(exc)) from None
        if not any(self.camera_id in v for v in self._capture.views.values()):
            raise CameraNotFoundError(
                self.camera_id, f"the capture in {self.capture_dir} has no frames of this camera"
            )
        self._next = 0

    def _do_arm(self, mode: TriggerMode) -> None:
        self._pending = []

    def _do_trigger(self) -> None:
        with self._lock_pending:
            self._pending.append(self._next)
            self._next += 1

    def _position(self, k: int) -> int:
        """Trigger k of the replay serves the k-th recorded frame set."""
        indices = self.recorded.frame_indices
        if k >= len(indices):
            raise CameraTimeoutError(self.camera_id, "the recorded capture has no more frames")
        return indices[k]

    def _do_grab(self, timeout_s: float) -> Frame:
        with self._lock_pending:
            if self.trigger_mode is TriggerMode.FREE_RUN and not self._pending:
                self._pending.append(self._next)
                self._next += 1
            if not self._pending:
                raise CameraTimeoutError(self.camera_id, "grab without a trigger")
            k = self._pending.pop(0)
        index = self._position(k)
        view = self.recorded.views[index].get(self.camera_id)
        path = self.recorded.layout.image_path(index, self.camera_id)
        if view is None or path is None:
            raise CameraTimeoutError(
                self.camera_id, f"view missing in the recorded frame set {index}"
            )
        return Frame(
            image=read_image(path),
            camera_id=self.camera_id,
            frame_id=view.frame_id,
            trigger_index=index,
            timestamp_ns=view.timestamp_ns,
        )

    def _do_close(self) -> None:
        self._pending = []

    def clean_plate(self) -> np.ndarray | None:
        path = CaptureLayout(self.capture_dir).background_path(self.camera_id)
        return read_image(path) if path is not None else None


def _factory(config: CameraConfig, rig: RigConfig, options: RigOptions) -> Camera:
    if options.replay_dir is None:
        raise CameraNotFoundError(config.id, "replay cameras need RigOptions.replay_dir")
    return ReplayCamera(config, options.replay_dir)


register_backend("replay", _factory)


def replay_rig_config(capture_dir: Path) -> RigConfig:
    """The capture's own ``rig.yaml`` with every camera served by the replay backend."""
    from drivers.config import load_rig

    rig = load_rig(CaptureLayout(Path(capture_dir)).rig_path)
    cameras = tuple(c.model_copy(update={"backend": "replay"}) for c in rig.cameras)
    fps = recorded_capture(Path(capture_dir)).fps
    trigger = rig.trigger.model_copy(update={"fps": fps})
    return rig.model_copy(update={"cameras": cameras, "trigger": trigger})
