"""Read a recorded capture directory (``drivers.recording``) into arrays for reconstruction.

This is the I/O side of ``stc_service.reconstruction`` (which is pure and never touches
files or ``drivers``): it turns the rig config into :class:`CameraCalib` values, reads the
images, and raises the reconstruction's own typed error for a frame it cannot read, so a
caller catches one exception type per frame. A frame task reads its frame set with
``open_capture(dir).frame(k)`` and hands it to ``reconstruct_frame`` itself::

    frame = open_capture(capture_dir).frame(k)
    mesh = reconstruct_frame(frame.images, frame.backgrounds, frame.cameras,
                             frame.params_for(params))

A worker opens a take once (``rig.yaml`` and the clean plates); reading a frame set reads
only its images, never the index, so frame sets that land while the take records need
nothing re-read.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from functools import cached_property, lru_cache
from pathlib import Path
from typing import Literal

import numpy as np

from drivers.config import RigConfig, RigConfigError, load_rig
from drivers.recording import (
    CaptureFormatError,
    CaptureIndex,
    CaptureLayout,
    complete_frames,
    find_image,
    read_index,
)
from drivers.recording import read_image as read_capture_image
from stc_service.reconstruction.calib import CameraCalib
from stc_service.reconstruction.errors import FailureReason, ReconstructionError
from stc_service.reconstruction.hull import VolumeBox
from stc_service.reconstruction.pipeline import ReconstructionParams


def camera_calibs(rig: RigConfig) -> tuple[CameraCalib, ...]:
    """The rig's cameras as reconstruction calibrations (same order)."""
    return tuple(
        CameraCalib(c.id, c.K_array, c.dist_array, c.R_array, c.t_array, c.width, c.height)
        for c in rig.cameras
    )


def volume_box(rig: RigConfig) -> VolumeBox:
    """The rig's capture volume."""
    lo, hi = rig.volume.min, rig.volume.max
    return VolumeBox((lo[0], lo[1], lo[2]), (hi[0], hi[1], hi[2]))


def read_image(path: Path) -> np.ndarray:
    """An image file -> (H, W, 3) RGB or (H, W) mono uint8 (``drivers.replay`` reads it).

    raises : ReconstructionError(CORRUPTED_IMAGE) when the file cannot be decoded
    """
    try:
        return read_capture_image(Path(path))
    except CaptureFormatError as exc:
        raise ReconstructionError(FailureReason.CORRUPTED_IMAGE, str(exc)) from None


def _fit_to_image(cam: CameraCalib, shape: tuple[int, ...]) -> CameraCalib:
    """The calibration rescaled to an image of another resolution (same aspect ratio)."""
    height, width = shape[:2]
    if (height, width) == cam.shape:
        return cam
    sx, sy = width / cam.width, height / cam.height
    if abs(sx - sy) * max(cam.width, cam.height) > 1.0:
        return cam  # not a rescaled image: reconstruction reports the size mismatch
    return cam.scaled(sx)


@dataclass(frozen=True)
class CaptureFrame:
    """One frame set of a capture, ready for ``reconstruct_frame``.

    images : camera id -> (H, W[, 3]) uint8 (missing and skipped views absent)
    backgrounds : camera id -> clean plate
    cameras : calibrations, resized to the images
    volume : the rig's capture volume; facing : (3,) float, the actor's start direction
    missing : cameras without a file in the frame set (the recorder writes none for a view
        it did not get)
    unreadable : camera id -> why its file was skipped (``on_unreadable="skip"``)
    """

    index: int
    images: Mapping[str, np.ndarray]
    backgrounds: Mapping[str, np.ndarray]
    cameras: tuple[CameraCalib, ...]
    volume: VolumeBox
    facing: np.ndarray
    missing: tuple[str, ...] = ()
    unreadable: Mapping[str, str] = field(default_factory=dict)

    def params_for(self, params: ReconstructionParams | None) -> ReconstructionParams:
        """``params`` (default: the defaults) in this capture's own volume."""
        return replace(params or ReconstructionParams(), volume=self.volume)


class Capture:
    """A recorded capture directory, opened for reading (rig and clean plates read once;
    the index only when ``fps`` or ``frame_indices`` is asked for).

    raises : CaptureFormatError (``drivers.recording``) for a directory that is not a
        readable capture: no or a bad rig.yaml, no or a bad index
    """

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        self.layout = CaptureLayout(self.root)
        if not self.layout.rig_path.is_file():
            raise CaptureFormatError(f"{self.root}: no rig.yaml; is this a capture directory?")
        try:
            self.rig = load_rig(self.layout.rig_path)
        except RigConfigError as exc:
            raise CaptureFormatError(f"{self.root}: {exc}") from None
        self.cameras = camera_calibs(self.rig)
        self.volume = volume_box(self.rig)
        self.facing = np.asarray(self.rig.actor.facing, dtype=np.float64)

    @cached_property
    def index(self) -> CaptureIndex:
        """The capture's index (raises CaptureFormatError)."""
        return read_index(self.root)

    @property
    def fps(self) -> float:
        return self.index.fps

    @property
    def frame_indices(self) -> tuple[int, ...]:
        """The frame sets on disk, in order (the index's list, else the folders)."""
        return self.index.frame_indices or tuple(complete_frames(self.root))

    @cached_property
    def backgrounds(self) -> dict[str, np.ndarray]:
        """camera id -> clean plate (cameras without a plate file are absent)."""
        plates = {}
        for cam in self.cameras:
            path = self.layout.background_path(cam.id)
            if path is not None:
                plates[cam.id] = read_image(path)
        return plates

    def frame(self, index: int, on_unreadable: Literal["fail", "skip"] = "fail") -> CaptureFrame:
        """Read frame set ``index``.

        on_unreadable : "fail" raises ReconstructionError(CORRUPTED_IMAGE) for a damaged
            file; "skip" treats that view as missing and records why
        raises : ReconstructionError(EMPTY_FRAME_SET) when the frame has no folder or files
        """
        folder = self.layout.frame_dir(index)
        if not folder.is_dir():
            raise ReconstructionError(
                FailureReason.EMPTY_FRAME_SET,
                f"{folder}: no such frame set (the capture has frames "
                f"{complete_frames(self.root)[:3]}...)",
            )
        images: dict[str, np.ndarray] = {}
        unreadable: dict[str, str] = {}
        missing: list[str] = []
        for cam in self.cameras:
            path = find_image(folder, cam.id)
            if path is None:
                missing.append(cam.id)
                continue
            try:
                images[cam.id] = read_image(path)
            except ReconstructionError as exc:
                if on_unreadable == "fail":
                    raise
                unreadable[cam.id] = exc.detail
        cameras = tuple(
            _fit_to_image(cam, images[cam.id].shape) if cam.id in images else cam
            for cam in self.cameras
        )
        return CaptureFrame(
            index=index,
            images=images,
            backgrounds=self.backgrounds,
            cameras=cameras,
            volume=self.volume,
            facing=self.facing,
            missing=tuple(missing),
            unreadable=unreadable,
        )


@lru_cache(maxsize=2)
def _opened(capture_dir: str, rig_mtime_ns: int) -> Capture:
    return Capture(Path(capture_dir))


def open_capture(capture_dir: Path) -> Capture:
    """The capture at ``capture_dir``, opened once per process and take (a worker keeps the
    last two; a rewritten ``rig.yaml`` opens it afresh). Raises CaptureFormatError."""
    root = Path(capture_dir).resolve()
    try:
        rig_mtime_ns = CaptureLayout(root).rig_path.stat().st_mtime_ns
    except OSError:
        rig_mtime_ns = -1  # Capture says what is missing
    return _opened(str(root), rig_mtime_ns)
