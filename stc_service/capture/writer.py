"""The recorded capture directory (DESIGN.md): written atomically, frame set by frame set.

::

    rig.yaml
    capture.json                       fps, frame count, action, per-frame timestamps, missing views
    frames/<frame:06d>/<camera_id>.png
    background/<camera_id>.png
    ground_truth.json, meshes/         simulated captures only

A frame set is written into a hidden temporary folder and renamed into place, and
``capture.json`` is rewritten atomically after each one, so an interrupted capture leaves
only complete frame sets and a ``capture.json`` that lists exactly those and says where
it stopped.
"""

from __future__ import annotations

import datetime as dt
import os
import shutil
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np

from drivers.base import Frame, GroundTruth
from drivers.config import RigConfig, dump_rig
from drivers.rig import FrameSet
from stc_service.export.ply import write_ply
from stc_service.export.skeleton_json import write_skeleton
from stc_service.fileio import atomic_write_bytes, atomic_write_json
from stc_service.skeleton.joints import JOINT_NAMES
from stc_service.skeleton.sequence import SkeletonSequence

CAPTURE_FORMAT = "stc-capture/1"
CaptureStatus = Literal["capturing", "complete", "interrupted", "failed"]
ImageFormat = Literal["png", "npy"]


class CaptureExistsError(FileExistsError):
    """The output directory already holds a capture."""


def encode_image(image: np.ndarray, image_format: ImageFormat) -> bytes:
    """RGB (H, W, 3) or mono (H, W) uint8 -> file bytes (PNG at low compression, or raw .npy)."""
    if image_format == "npy":
        from io import BytesIO

        buf = BytesIO()
        np.save(buf, np.ascontiguousarray(image), allow_pickle=False)
        return buf.getvalue()
    bgr = cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if image.ndim == 3 else image
    ok, data = cv2.imencode(".png", bgr, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise ValueError("PNG encoding failed")
    return data.tobytes()


def _now() -> str:
    return dt.datetime.now(dt.timezone.utc).isoformat(timespec="milliseconds")


class CaptureWriter:
    """Writes one recorded capture directory."""

    def __init__(
        self,
        out_dir: Path,
        rig: RigConfig,
        *,
        fps: float,
        frames_planned: int,
        action: str = "",
        notes: str = "",
        source: str = "",
        image_format: ImageFormat = "png",
        overwrite: bool = False,
    ) -> None:
        self.out_dir = Path(out_dir)
        if (self.out_dir / "capture.json").exists():
            if not overwrite:
                raise CaptureExistsError(
                    f"{self.out_dir} already holds a capture; choose another directory "
                    "or pass overwrite"
                )
            shutil.rmtree(self.out_dir)
        (self.out_dir / "frames").mkdir(parents=True, exist_ok=True)
        self.image_format = image_format
        self._pool = ThreadPoolExecutor(max_workers=min(8, os.cpu_count() or 1))
        self._truth: list[tuple[int, np.ndarray]] = []
        self._meta: dict[str, Any] = {
            "format": CAPTURE_FORMAT,
            "status": "capturing",
            "action": action,
            "notes": notes,
            "source": source,
            "fps": fps,
            "frames_planned": frames_planned,
            "frame_count": 0,
            "cameras": list(rig.camera_ids),
            "started_at": _now(),
            "finished_at": None,
            "stopped_at": None,
            "error": None,
            "missing_views": {},
            "flagged_frames": [],
            "frames": [],
        }
        dump_rig(rig, self.out_dir / "rig.yaml")
        self._flush()

    @property
    def meta(self) -> dict[str, Any]:
        return self._meta

    def _flush(self) -> None:
        atomic_write_json(self.out_dir / "capture.json", self._meta)

    def write_backgrounds(self, plates: dict[str, np.ndarray]) -> None:
        for cam_id, image in plates.items():
            data = encode_image(image, self.image_format)
            atomic_write_bytes(self.out_dir / "background" / f"{cam_id}.{self.image_format}", data)

    def write_frame_set(self, frame_set: FrameSet, truth: GroundTruth | None = None) -> None:
        index = frame_set.trigger_index
        final = self.out_dir / "frames" / f"{index:06d}"
        staging = self.out_dir / "frames" / f".staging-{index:06d}"
        if staging.exists():
            shutil.rmtree(staging)
        staging.mkdir()

        def write(item: tuple[str, Frame]) -> None:
            cam_id, frame = item
            data = encode_image(frame.image, self.image_format)
            (staging / f"{cam_id}.{self.image_format}").write_bytes(data)

        # PNG encoding releases the GIL: one frame set's views are encoded in parallel
        list(self._pool.map(write, frame_set.frames.items()))
        if final.exists():
            shutil.rmtree(final)
        staging.rename(final)
        if truth is not None:
            write_ply(self.out_dir / "meshes" / f"{index:06d}.ply", truth.vertices, truth.faces)
            if truth.joint_names != JOINT_NAMES:
                raise ValueError("ground-truth joints are not in the standard joint order")
            self._truth.append((index, truth.joints))
        self._record(frame_set)

    def _record(self, frame_set: FrameSet) -> None:
        meta = self._meta
        meta["frames"].append(
            {
                "index": frame_set.trigger_index,
                "timestamps_ns": {c: f.timestamp_ns for c, f in frame_set.frames.items()},
                "frame_ids": {c: f.frame_id for c, f in frame_set.frames.items()},
                "missing": list(frame_set.missing),
                "spread_ns": frame_set.timestamp_spread_ns,
                "frame_ids_agree": frame_set.frame_ids_agree,
                "flags": list(frame_set.flags),
            }
        )
        meta["frame_count"] = len(meta["frames"])
        for cam in frame_set.missing:
            meta["missing_views"][cam] = meta["missing_views"].get(cam, 0) + 1
        if frame_set.flags:
            meta["flagged_frames"].append(frame_set.trigger_index)
        self._flush()
        if self._truth and len(self._truth) % 10 == 0:
            self._write_truth()

    def _write_truth(self) -> None:
        indices = np.array([k for k, _ in self._truth])
        joints = np.stack([j for _, j in self._truth])
        sequence = SkeletonSequence.from_arrays(
            joints, fps=float(self._meta["fps"]), stage="truth", frame_indices=indices
        )
        write_skeleton(self.out_dir / "ground_truth.json", sequence)

    def finish(self, status: CaptureStatus, error: str | None = None) -> dict[str, Any]:
        meta = self._meta
        meta["status"] = status
        meta["finished_at"] = _now()
        meta["error"] = error
        if status != "complete" and meta["frames"]:
            meta["stopped_at"] = meta["frames"][-1]["index"] + 1
        elif status != "complete":
            meta["stopped_at"] = 0
        self._flush()
        if self._truth:
            self._write_truth()
        for leftover in (self.out_dir / "frames").glob(".staging-*"):
            shutil.rmtree(leftover, ignore_errors=True)
        self._pool.shutdown(wait=True)
        return meta
