"""Reading a recorded calibration take: its rig, its frames, and what the take says of itself.

A calibration take is an ordinary recorded capture directory (``drivers.recording``); a
simulated one also holds ``calibration_take.json`` (the board, which frame shows it on the
floor and where it lies), which ``stc calibrate`` uses as defaults.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TypeVar

import numpy as np

from drivers.config import RigConfig, RigConfigError, load_rig
from drivers.recording import CaptureFormatError, CaptureLayout, read_image, read_index
from stc_service.calibration.board import BoardSpec
from stc_service.calibration.errors import CalibrationError
from stc_service.calibration.world import FloorPlacement

TAKE_FILE = "calibration_take.json"
T = TypeVar("T")


@dataclass(frozen=True)
class TakeInfo:
    """What a calibration take records about itself (all optional for real takes)."""

    board: BoardSpec | None = None
    floor_frame: int | None = None
    floor: FloorPlacement | None = None
    scene: str = "board"

    def to_json(self) -> dict[str, object]:
        return {
            "board": asdict(self.board) if self.board else None,
            "floor_frame": self.floor_frame,
            "floor": asdict(self.floor) if self.floor else None,
            "scene": self.scene,
        }


def read_take_info(capture_dir: Path) -> TakeInfo:
    path = Path(capture_dir) / TAKE_FILE
    if not path.is_file():
        return TakeInfo()
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
        board = BoardSpec(**raw["board"]) if raw.get("board") else None
        floor = raw.get("floor")
        placement = (
            FloorPlacement(
                center_xy=tuple(floor["center_xy"]),
                yaw_deg=float(floor["yaw_deg"]),
                thickness_m=float(floor["thickness_m"]),
            )
            if floor
            else None
        )
        frame = raw.get("floor_frame")
        return TakeInfo(
            board, None if frame is None else int(frame), placement, raw.get("scene", "board")
        )
    except (ValueError, KeyError, TypeError) as exc:
        raise CalibrationError(f"{path}: malformed calibration take file ({exc})") from None


def write_take_info(capture_dir: Path, info: TakeInfo) -> None:
    from stc_service.fileio import atomic_write_json

    atomic_write_json(Path(capture_dir) / TAKE_FILE, info.to_json())


@dataclass(frozen=True)
class CalibrationTakeFiles:
    """rig : the capture's rig.yaml (only ids, sizes and device fields are used);
    frames : recorded frame indices; views : frame -> camera ids recorded in it."""

    root: Path
    rig: RigConfig
    frames: tuple[int, ...]
    views: dict[int, tuple[str, ...]]

    def image_path(self, frame: int, camera_id: str) -> Path | None:
        return CaptureLayout(self.root).image_path(frame, camera_id)


def open_take(capture_dir: Path) -> CalibrationTakeFiles:
    """Read the rig and the frame index; raises :class:`CalibrationError` with the reason."""
    root = Path(capture_dir).resolve()
    if not root.is_dir():
        raise CalibrationError(f"{capture_dir}: no such capture directory")
    try:
        rig = load_rig(CaptureLayout(root).rig_path)
        index = read_index(root)
    except (RigConfigError, CaptureFormatError) as exc:
        raise CalibrationError(str(exc)) from None
    if not index.frame_indices:
        raise CalibrationError(f"{capture_dir}: the capture has no frames")
    views = {f.index: tuple(sorted(f.timestamps_ns)) for f in index.frames}
    return CalibrationTakeFiles(root, rig, index.frame_indices, views)


def read_view(take: CalibrationTakeFiles, frame: int, camera_id: str) -> np.ndarray:
    """One recorded view; a listed view whose file is missing or unreadable raises
    :class:`CalibrationError` naming the file (a take with a corrupted image is not used)."""
    path = take.image_path(frame, camera_id)
    if path is None:
        raise CalibrationError(
            f"{take.root}: frame {frame} lists camera {camera_id} but has no image file"
        )
    try:
        return read_image(path)
    except CaptureFormatError as exc:
        raise CalibrationError(f"corrupted image: {exc}; re-record or delete it") from None


def map_views(
    take: CalibrationTakeFiles,
    work: Callable[[int, str, np.ndarray], T],
    frames: tuple[int, ...] | None = None,
    on_done: Callable[[], None] | None = None,
) -> list[T]:
    """``work(frame, camera, image)`` over every recorded view, in order, on a few threads
    (PNG decoding and OpenCV release the GIL)."""
    wanted = frames if frames is not None else take.frames
    ids = set(take.rig.camera_ids)
    jobs = [(f, cid) for f in wanted for cid in take.views[f] if cid in ids]

    def run(job: tuple[int, str]) -> T:
        result = work(job[0], job[1], read_view(take, *job))
        if on_done is not None:
            on_done()
        return result

    with ThreadPoolExecutor(max_workers=min(8, os.cpu_count() or 1)) as pool:
        return list(pool.map(run, jobs))
