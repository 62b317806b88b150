"""Replay: serve a recorded capture directory as if it were a live rig.

Each trigger k serves ``frames/<k:06d>/<camera>.png`` (or .jpg / .npy) with the frame id
and device timestamp recorded in ``capture.json``; a view that was missing when the
capture was recorded is missing again (the grab times out), so a replayed capture yields
the same frame sets as the live one did.
"""

from __future__ import annotations

import json
import threading
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import cv2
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
from drivers.registry import RigOptions, register_backend

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".npy")


class CaptureFormatError(ValueError):
    """A directory that is not a readable recorded capture."""


@dataclass(frozen=True)
class RecordedView:
    frame_id: int
    timestamp_ns: int


@dataclass(frozen=True)
class RecordedCapture:
    """The index of a recorded capture directory (``capture.json``)."""

    root: Path
    fps: float
    frame_indices: tuple[int, ...]
    views: dict[int, dict[str, RecordedView]]

    def frame_dir(self, index: int) -> Path:
        return self.root / "frames" / f"{index:06d}"

    def image_path(self, index: int, camera_id: str) -> Path | None:
        folder = self.frame_dir(index)
        for suffix in IMAGE_SUFFIXES:
            path = folder / f"{camera_id}{suffix}"
            if path.is_file():
                return path
        return None


def read_image(path: Path) -> np.ndarray:
    """An image file (.png/.jpg/.npy) as RGB (H, W, 3) or mono (H, W) uint8.

    16-bit images keep their top byte, an alpha channel is dropped; raises
    :class:`CaptureFormatError` naming the file when it cannot be decoded.
    """
    path = Path(path)
    try:
        if path.suffix.lower() == ".npy":
            image = np.load(path, allow_pickle=False)
        else:
            data = np.fromfile(path, dtype=np.uint8)
            image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
            if image is not None and image.ndim == 3:
                code = cv2.COLOR_BGRA2RGB if image.shape[2] == 4 else cv2.COLOR_BGR2RGB
                image = cv2.cvtColor(image, code)
    except (OSError, ValueError) as exc:
        raise CaptureFormatError(f"{path}: cannot be read ({exc})") from None
    if image is None:
        raise CaptureFormatError(
            f"{path}: not a decodable image (truncated or damaged file); re-export it or "
            "delete it so the view counts as missing"
        )
    image = np.asarray(image)
    if image.dtype == np.uint16:  # 16-bit PNGs of some cameras: keep the top byte
        image = (image >> 8).astype(np.uint8)
    if image.dtype != np.uint8 or image.ndim not in (2, 3):
        raise CaptureFormatError(
            f"{path}: expected an 8-bit (H, W) or (H, W, 3) image, got {image.dtype} {image.shape}"
        )
    return image


@lru_cache(maxsize=8)
def read_capture_index(root: Path) -> RecordedCapture:
    """Parse ``capture.json``; raises :class:`CaptureFormatError` with the reason."""
    meta_path = root / "capture.json"
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CaptureFormatError(f"{root}: no capture.json; not a recorded capture") from None
    except json.JSONDecodeError as exc:
        raise CaptureFormatError(f"{meta_path}: not valid JSON ({exc})") from None
    try:
        views: dict[int, dict[str, RecordedView]] = {}
        for entry in meta["frames"]:
            views[int(entry["index"])] = {
                cam: RecordedView(int(entry["frame_ids"][cam]), int(stamp))
                for cam, stamp in entry["timestamps_ns"].items()
            }
        return RecordedCapture(
            root=root, fps=float(meta["fps"]), frame_indices=tuple(sorted(views)), views=views
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise CaptureFormatError(f"{meta_path}: missing or malformed field ({exc})") from None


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
            self._capture = read_capture_index(self.capture_dir.resolve())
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
        path = self.recorded.image_path(index, self.camera_id)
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
        for suffix in IMAGE_SUFFIXES:
            path = self.capture_dir / "background" / f"{self.camera_id}{suffix}"
            if path.is_file():
                return read_image(path)
        return None


def _factory(config: CameraConfig, rig: RigConfig, options: RigOptions) -> Camera:
    if options.replay_dir is None:
        raise CameraNotFoundError(config.id, "replay cameras need RigOptions.replay_dir")
    return ReplayCamera(config, options.replay_dir)


register_backend("replay", _factory)


def replay_rig_config(capture_dir: Path) -> RigConfig:
    """The capture's own ``rig.yaml`` with every camera served by the replay backend."""
    from drivers.config import load_rig

    rig = load_rig(Path(capture_dir) / "rig.yaml")
    cameras = tuple(c.model_copy(update={"backend": "replay"}) for c in rig.cameras)
    fps = read_capture_index(Path(capture_dir).resolve()).fps
    trigger = rig.trigger.model_copy(update={"fps": fps})
    return rig.model_copy(update={"cameras": cameras, "trigger": trigger})
