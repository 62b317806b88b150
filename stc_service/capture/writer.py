"""Writes one recorded capture directory (``drivers.recording`` owns its layout and index).

The trigger loop only hands frame sets over (:meth:`CaptureWriter.write_frame_set` returns
at once); a committer thread encodes each set's views on an encoder pool, writes them into
the set's staging folder, renames it into place and appends the set to ``capture.jsonl``,
in trigger order. So a slow disk or encoder never delays the trigger: frame sets queue in
memory instead, up to ``max_pending_bytes`` of images (past that the hand-over waits, the
one case where the disk slows the trigger, rather than the host running out of memory).
``capture.json`` is written once, by :meth:`CaptureWriter.finish`, after the last set.

An interrupted capture leaves only complete frame sets, and an index that lists exactly
those and says where it stopped.
"""

from __future__ import annotations

import logging
import os
import queue
import shutil
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from drivers.base import Frame, GroundTruth
from drivers.config import RigConfig, dump_rig
from drivers.recording import (
    CaptureLayout,
    CaptureStatus,
    FrameRecord,
    ImageFormat,
    IndexWriter,
    encode_image,
)
from drivers.rig import FrameSet
from stc_service.export.ply import write_ply
from stc_service.export.skeleton_json import write_skeleton
from stc_service.fileio import atomic_write_bytes, atomic_write_json
from stc_service.skeleton.joints import JOINT_NAMES
from stc_service.skeleton.sequence import SkeletonSequence

__all__ = ["CaptureExistsError", "CaptureWriter", "Encoder", "encode_image"]

Encoder = Callable[[np.ndarray, ImageFormat], bytes]
"""image (H, W[, 3]) uint8, format -> file bytes (``drivers.recording.encode_image``)."""
OnStored = Callable[[FrameSet], None]
"""Called on the committer thread once a frame set is on disk and in the index."""

DEFAULT_MAX_PENDING_BYTES = 4 << 30
log = logging.getLogger(__name__)


class CaptureExistsError(FileExistsError):
    """The output directory already holds a capture."""


class CaptureWriter:
    """Writes one recorded capture directory, frame set by frame set, off the caller's thread."""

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
        encoder: Encoder = encode_image,
        encoder_threads: int | None = None,
        max_pending_bytes: int = DEFAULT_MAX_PENDING_BYTES,
    ) -> None:
        self.out_dir = Path(out_dir)
        self.layout = CaptureLayout(self.out_dir)
        if self.layout.has_index:
            if not overwrite:
                raise CaptureExistsError(
                    f"{self.out_dir} already holds a capture; choose another directory "
                    "or pass overwrite"
                )
            shutil.rmtree(self.out_dir)
        self.layout.frames_dir.mkdir(parents=True, exist_ok=True)
        self.image_format = image_format
        self.fps = fps
        self._encode = encoder
        self._pool = ThreadPoolExecutor(
            max_workers=encoder_threads or min(8, os.cpu_count() or 1),
            thread_name_prefix="capture-encode",
        )
        self._truth: list[tuple[int, np.ndarray]] = []
        dump_rig(rig, self.layout.rig_path)
        self.index = IndexWriter(
            self.out_dir,
            {
                "action": action,
                "notes": notes,
                "source": source,
                "fps": fps,
                "frames_planned": frames_planned,
                "cameras": list(rig.camera_ids),
            },
        )
        self.on_stored: OnStored | None = None
        self.write_s = 0.0
        """Seconds the committer spent encoding and writing frame sets."""
        self.error: BaseException | None = None
        """The first failure of the committer (a full disk, a failed encode); later sets are
        dropped, and the capture should stop."""
        self._max_pending = max_pending_bytes
        self._pending_bytes = 0
        self._room = threading.Condition()
        self._queue: queue.SimpleQueue[tuple[FrameSet, GroundTruth | None] | None] = (
            queue.SimpleQueue()
        )
        self._committer = threading.Thread(
            target=self._commit_loop, name="capture-commit", daemon=True
        )
        self._committer.start()
        self._finished: dict[str, Any] | None = None

    @property
    def frames_stored(self) -> int:
        return self.index.frame_count

    def write_backgrounds(self, plates: dict[str, np.ndarray]) -> None:
        """The clean plates, always PNG (the capture directory's contract: one plate per
        camera, written once per take, so raw frames gain nothing here)."""
        for cam_id, image in plates.items():
            atomic_write_bytes(
                self.layout.background_dir / f"{cam_id}.png", self._encode(image, "png")
            )

    def write_frame_set(self, frame_set: FrameSet, truth: GroundTruth | None = None) -> None:
        """Queue a frame set for writing; returns at once (raises the committer's error)."""
        if self.error is not None:
            raise self.error
        size = sum(f.image.nbytes for f in frame_set.frames.values())
        with self._room:
            # an empty queue always takes a set, however large
            while self._pending_bytes and self._pending_bytes + size > self._max_pending:
                self._room.wait(0.1)
            self._pending_bytes += size
        self._queue.put((frame_set, truth))

    # --- the committer thread ----------------------------------------------------------
    def _commit_loop(self) -> None:
        while (item := self._queue.get()) is not None:
            frame_set, truth = item
            start = time.perf_counter()
            try:
                if self.error is None:
                    self._store(frame_set, truth)
            except BaseException as exc:  # noqa: BLE001 - handed to the trigger loop
                self.error = exc
            finally:
                self.write_s += time.perf_counter() - start
                with self._room:
                    self._pending_bytes -= sum(f.image.nbytes for f in frame_set.frames.values())
                    self._room.notify_all()
            if self.error is None and self.on_stored is not None:
                try:
                    self.on_stored(frame_set)
                except Exception:  # an observer's failure must not stop the recording
                    log.exception("frame set %d: on_stored failed", frame_set.trigger_index)

    def _store(self, frame_set: FrameSet, truth: GroundTruth | None) -> None:
        index = frame_set.trigger_index
        final = self.layout.frame_dir(index)
        staging = self.layout.staging_dir(index)
        if staging.exists():
            shutil.rmtree(staging)
        staging.mkdir()

        def write(item: tuple[str, Frame]) -> None:
            cam_id, frame = item
            data = self._encode(frame.image, self.image_format)
            (staging / f"{cam_id}.{self.image_format}").write_bytes(data)

        # PNG encoding releases the GIL: one frame set's views are encoded in parallel
        list(self._pool.map(write, frame_set.frames.items()))
        if final.exists():
            shutil.rmtree(final)
        staging.rename(final)
        if truth is not None:
            if truth.joint_names != JOINT_NAMES:
                raise ValueError("ground-truth joints are not in the standard joint order")
            write_ply(self.out_dir / "meshes" / f"{index:06d}.ply", truth.vertices, truth.faces)
            self._truth.append((index, truth.joints))
        self.index.append(
            FrameRecord(
                index=index,
                timestamps_ns={c: f.timestamp_ns for c, f in frame_set.frames.items()},
                frame_ids={c: f.frame_id for c, f in frame_set.frames.items()},
                missing=tuple(frame_set.missing),
                flags=tuple(frame_set.flags),
                spread_ns=frame_set.timestamp_spread_ns,
                frame_ids_agree=frame_set.frame_ids_agree,
            )
        )
        if len(self._truth) % 10 == 0:
            self._write_truth()

    def _write_truth(self) -> None:
        if not self._truth:
            return
        indices = np.array([k for k, _ in self._truth])
        joints = np.stack([j for _, j in self._truth])
        sequence = SkeletonSequence.from_arrays(
            joints, fps=float(self.fps), stage="truth", frame_indices=indices
        )
        write_skeleton(self.out_dir / "ground_truth.json", sequence)

    def drain(self) -> None:
        """Wait until every queued frame set is written (or dropped after a failure)."""
        self._queue.put(None)
        self._committer.join()

    def finish(self, status: CaptureStatus, error: str | None = None) -> dict[str, Any]:
        """Write what is queued, end the index, write ``capture.json``; returns its document.

        A committer failure turns a ``complete`` capture into ``failed``.
        """
        if self._finished is not None:
            return self._finished
        self.drain()
        if self.error is not None and status == "complete":
            status, error = "failed", f"{type(self.error).__name__}: {self.error}"
        summary = self.index.finish(status, error)
        atomic_write_json(self.layout.summary_path, summary)
        self._write_truth()
        for leftover in self.layout.frames_dir.glob(".staging-*"):
            shutil.rmtree(leftover, ignore_errors=True)
        self._pool.shutdown(wait=True)
        self._finished = summary
        return summary
