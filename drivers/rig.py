"""The rig: every camera of a rig config, one trigger source, synchronized frame sets."""

from __future__ import annotations

import time
from collections.abc import Generator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from drivers.base import (
    Camera,
    CameraError,
    CameraState,
    Frame,
    GroundTruth,
    Trigger,
)
from drivers.config import RigConfig
from drivers.registry import RigOptions, create_camera
from drivers.trigger.software import SoftwareFanOutTrigger
from drivers.trigger.sync import check_sync


@dataclass(frozen=True)
class FrameSet:
    """The frames of one trigger.

    frames : camera id -> Frame, only the cameras that delivered
    missing : camera ids that did not deliver (timeout, disconnect, fault)
    """

    trigger_index: int
    frames: dict[str, Frame]
    missing: tuple[str, ...]
    timestamp_spread_ns: int
    frame_ids_agree: bool
    flags: tuple[str, ...] = ()

    @property
    def complete(self) -> bool:
        return not self.missing


class CameraStatus(BaseModel):
    """One camera of the rig now. The API's ``CameraOut`` is this model (same names) plus
    what the service adds (when the host last stored a frame, the thumbnail's URL)."""

    model_config = ConfigDict(frozen=True)

    id: str
    backend: str
    state: str
    model: str
    serial: str
    width: int
    height: int
    fps: float
    frames_grabbed: int
    frames_dropped: int
    last_frame_ns: int | None = Field(description="Device timestamp of the last frame.")
    last_error: str | None
    sync_flags: int = Field(
        default=0,
        description="Frame sets in which this camera was off the others' timestamps or out "
        "of step.",
    )


class Rig:
    """Opens every camera, arms the trigger and yields synchronized frame sets.

    A camera that fails to deliver is recorded in ``FrameSet.missing`` and the capture
    goes on; a camera that disconnects stays missing for the rest of the capture.
    """

    def __init__(
        self,
        cameras: Sequence[Camera],
        trigger: Trigger | None = None,
        *,
        config: RigConfig | None = None,
        sync_tolerance_ns: int = 1_000_000,
        grab_timeout_s: float = 1.0,
    ) -> None:
        self.cameras: dict[str, Camera] = {c.camera_id: c for c in cameras}
        self.trigger = trigger or SoftwareFanOutTrigger()
        self.config = config
        self.sync_tolerance_ns = sync_tolerance_ns
        self.grab_timeout_s = grab_timeout_s
        self.fps = config.trigger.fps if config else 30.0
        self._last_error: dict[str, str] = {}
        self._sync_flags: dict[str, int] = {}
        self._pool: ThreadPoolExecutor | None = None

    @classmethod
    def from_config(
        cls, config: RigConfig, options: RigOptions | None = None, **kwargs: object
    ) -> Rig:
        from drivers.trigger.factory import create_trigger

        options = options or RigOptions()
        cameras = [create_camera(cam, config, options) for cam in config.cameras]
        trigger = create_trigger(config.trigger, n_cameras=len(cameras))
        return cls(cameras, trigger, config=config, **kwargs)  # type: ignore[arg-type]

    # --- lifecycle -----------------------------------------------------------------
    def open(self) -> None:
        opened: list[Camera] = []
        try:
            for cam in self.cameras.values():
                cam.open()
                opened.append(cam)
        except Exception:
            for cam in opened:
                cam.close()
            raise

    def close(self) -> None:
        """Close every camera and the trigger, and stop the grab threads (a later
        ``open`` or ``capture`` starts new ones)."""
        for cam in self.cameras.values():
            try:
                cam.close()
            except CameraError as exc:
                self._last_error[cam.camera_id] = str(exc)
        self.trigger.close()
        pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True)

    def __enter__(self) -> Rig:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _grab_pool(self) -> ThreadPoolExecutor:
        if self._pool is None:
            self._pool = ThreadPoolExecutor(
                max_workers=min(16, max(1, len(self.cameras))), thread_name_prefix="rig-grab"
            )
        return self._pool

    def prepare_take(self, action: str) -> None:
        """Every camera gets ready for a take labelled ``action`` (``Camera.prepare_take``)."""
        for cam in self.cameras.values():
            cam.prepare_take(action)

    # --- capture -------------------------------------------------------------------
    def capture(self, n_frames: int, fps: float | None = None) -> Generator[FrameSet, None, None]:
        """Fire ``n_frames`` triggers at ``fps`` and yield one frame set per trigger.

        The generator arms the cameras on first iteration and disarms them when it is
        exhausted or closed, so a consumer that stops early leaves the rig usable.
        """
        if n_frames < 0:
            raise ValueError("n_frames must be >= 0")
        fps = fps or self.fps
        self.fps = fps
        period_s = 1.0 / fps
        armed = self._arm(fps)
        last_ids: dict[str, tuple[int, int]] = {}  # camera -> (trigger index, frame id)
        try:
            start = time.monotonic()
            for k in range(n_frames):
                # pace the trigger like a real rig; a slow consumer only delays, never skips
                delay = start + k * period_s - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                index = self.trigger.fire()
                frames, missing = self._collect([c for c in armed if c.state is CameraState.ARMED])
                missing += [
                    c.camera_id
                    for c in armed
                    if c.camera_id not in frames and c.camera_id not in missing
                ]
                expected = {cam: fid + (index - k_prev) for cam, (k_prev, fid) in last_ids.items()}
                report = check_sync(frames, self.sync_tolerance_ns, expected)
                for cam, frame in frames.items():
                    last_ids[cam] = (index, frame.frame_id)
                for cam in report.off_step:
                    self._sync_flags[cam] = self._sync_flags.get(cam, 0) + 1
                yield FrameSet(
                    trigger_index=index,
                    frames=frames,
                    missing=tuple(sorted(missing)),
                    timestamp_spread_ns=report.spread_ns,
                    frame_ids_agree=report.frame_ids_agree,
                    flags=report.flags,
                )
        finally:
            self._disarm(armed)

    def _arm(self, fps: float) -> list[Camera]:
        armed: list[Camera] = []
        for cam in self.cameras.values():
            if cam.state is CameraState.DISCONNECTED:
                cam.close()
            if cam.state is CameraState.CLOSED:
                try:
                    cam.open()
                except CameraError as exc:
                    self._last_error[cam.camera_id] = str(exc)
                    continue
            try:
                cam.expect_trigger_rate(fps)
                cam.arm(self.trigger.camera_mode)
            except CameraError as exc:
                self._last_error[cam.camera_id] = str(exc)
                continue
            armed.append(cam)
        if not armed:
            raise CameraError(
                "rig", "no camera could be armed: " + "; ".join(self._last_error.values())
            )
        self.trigger.arm(armed)
        return armed

    def _disarm(self, cameras: list[Camera]) -> None:
        for cam in cameras:
            if cam.state is CameraState.ARMED:
                try:
                    cam.disarm()
                except CameraError as exc:
                    self._last_error[cam.camera_id] = str(exc)

    def _collect(self, cameras: list[Camera]) -> tuple[dict[str, Frame], list[str]]:
        """Grab one frame from each camera: each gets ``grab_timeout_s`` from the start.

        Cameras with a ``buffered_grab`` are taken in turn on this thread, each waiting at
        most until the common deadline (with 50 of them a thread hand-off per frame cost
        about as much CPU as the grabs themselves); the others on the grab threads.
        """

        def grab(cam: Camera, timeout_s: float) -> Frame | CameraError:
            try:
                return cam.grab(timeout_s)
            except CameraError as exc:
                return exc

        pooled = [c for c in cameras if not c.buffered_grab]
        futures = {
            c.camera_id: self._grab_pool().submit(grab, c, self.grab_timeout_s) for c in pooled
        }
        deadline = time.monotonic() + self.grab_timeout_s
        results: dict[str, Frame | CameraError] = {}
        for cam in cameras:
            if cam.buffered_grab:
                # a frame already received is returned at once, even past the deadline
                results[cam.camera_id] = grab(cam, max(0.001, deadline - time.monotonic()))
        frames: dict[str, Frame] = {}
        missing: list[str] = []
        for cam in cameras:
            done = results.get(cam.camera_id)
            result = done if done is not None else futures[cam.camera_id].result()
            if isinstance(result, Frame):
                frames[cam.camera_id] = result
            else:
                missing.append(cam.camera_id)
                self._last_error[cam.camera_id] = str(result)
        return frames, missing

    # --- what some backends know beyond images -------------------------------------
    def clean_plates(self) -> dict[str, np.ndarray]:
        """Background plates of the cameras that have one (sim, replay)."""
        plates = {}
        for cam_id, cam in self.cameras.items():
            plate = cam.clean_plate()
            if plate is not None:
                plates[cam_id] = plate
        return plates

    def ground_truth(self, trigger_index: int) -> GroundTruth | None:
        """The true scene at a trigger when the source is simulated, else None."""
        for cam in self.cameras.values():
            truth = cam.ground_truth(trigger_index)
            if truth is not None:
                return truth
        return None

    # --- status --------------------------------------------------------------------
    def status(self) -> list[CameraStatus]:
        out = []
        for cam in self.cameras.values():
            info = cam.info()
            out.append(
                CameraStatus(
                    id=cam.camera_id,
                    backend=info.backend,
                    state=cam.state.value,
                    model=info.model,
                    serial=info.serial,
                    width=info.width,
                    height=info.height,
                    fps=self.fps,
                    frames_grabbed=cam.frames_grabbed,
                    frames_dropped=cam.frames_dropped,
                    last_frame_ns=cam.last_frame_ns,
                    last_error=self._last_error.get(cam.camera_id),
                    sync_flags=self._sync_flags.get(cam.camera_id, 0),
                )
            )
        return out
