"""The live skeleton preview: the newest frame set of a running take -> a quick skeleton.

The work runs in separate, lower-priority processes (``reconstruction.preview``'s quick
path is Python-heavy; in the capture process it would hold the GIL against the trigger
loop and the encoders). The capture side only keeps a reference to the newest frame set
(:meth:`LivePreview.offer`, called on the trigger loop: no copy, no wait). One feeder
thread per worker waits for its worker to be free, shrinks the newest set's views to the
preview size straight into a block of shared memory that its worker reads, sends the
worker a short message and waits for the skeleton: latest wins, the sets that arrive while
every worker is busy are skipped, and the skeletons are published in frame order. The
recorded take is never touched: the images are only read, and the workers get shrunk
copies.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing as mp
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from multiprocessing.shared_memory import SharedMemory
from typing import Any

import cv2
import numpy as np

from drivers.config import RigConfig
from drivers.rig import FrameSet
from stc_service.capture.preview_worker import (
    WORKER_NICE,
    FrameLayout,
    layout_views,
    worker_main,
)
from stc_service.jobs.capture_io import camera_calibs, volume_box
from stc_service.reconstruction.preview import PreviewParams, preview_size, shrink

log = logging.getLogger(__name__)
START_TIMEOUT_S = 120.0
ORDER_WAIT_S = 5.0
"""How long a finished skeleton waits for an older frame set another worker is still
previewing, so that both are published in frame order instead of the older one dropped
(a quick-path skeleton takes well under a second)."""


@dataclass(frozen=True)
class PreviewSkeleton:
    """One preview skeleton.

    joints : (20, 3) float world metres, NaN where not found
    index : the trigger index of the frame set it was made from
    captured_at : host time (epoch s) the frame set was handed over by the trigger loop
    published_at : host time (epoch s) the skeleton was ready
    compute_s : seconds the worker spent on it (wall clock)
    cpu_s : CPU seconds the worker spent on it (its cost on an idle machine)
    skipped : frame sets of this take not previewed so far (the worker was busy)
    """

    sequence_id: str
    index: int
    joints: np.ndarray
    captured_at: float
    published_at: float
    compute_s: float
    skipped: int
    cpu_s: float = 0.0

    @property
    def age_s(self) -> float:
        """From the frame set's capture to the skeleton being ready."""
        return self.published_at - self.captured_at

    def payload(self) -> dict[str, Any]:
        """The ``preview`` event's data (JSON)."""
        return {
            "id": self.sequence_id,
            "index": self.index,
            "joints": [
                None if not np.isfinite(p).all() else [round(float(c), 4) for c in p]
                for p in self.joints
            ],
            "captured_at": self.captured_at,
            "published_at": self.published_at,
            "age_s": round(self.age_s, 3),
            "compute_s": round(self.compute_s, 3),
            "skipped": self.skipped,
        }


@dataclass
class _Take:
    sequence_id: str
    newest: tuple[FrameSet, float] | None = None
    offered: int = 0
    previewed: int = 0
    failed: int = 0
    late: int = 0
    """previewed, but another worker had published a newer frame set first"""
    last_published: int = -1
    failures: list[str] = field(default_factory=list)
    in_flight: set[int] = field(default_factory=set)
    """trigger indices the workers are previewing now"""


class _SharedFrames:
    """The block of shared memory one worker reads its frame sets from: every camera's
    shrunk view at a fixed place (``FrameLayout``), written by the feeder while the worker
    waits, read by the worker while the feeder waits (no pickling of pixels, no pipe
    traffic but a short message; the capture process's GIL is held only for the call)."""

    def __init__(self, shapes: Mapping[str, tuple[int, ...]]) -> None:
        layout: FrameLayout = {}
        offset = 0
        for camera_id, shape in shapes.items():
            layout[camera_id] = (offset, shape)
            offset += int(np.prod(shape))
        self.memory = SharedMemory(create=True, size=max(offset, 1))
        self.layout = layout
        self.views = layout_views(self.memory, layout)

    def write(self, frame_set: FrameSet) -> list[str]:
        """Shrink the set's views into the block; returns the cameras written (a camera
        whose image does not match its clean plate's channels or type is left out)."""
        written = []
        for camera_id, frame in frame_set.frames.items():
            view = self.views.get(camera_id)
            image = frame.image
            if (
                view is None
                or image.dtype != np.uint8
                or image.ndim != view.ndim
                or image.shape[2:] != view.shape[2:]
            ):
                continue
            if image.shape == view.shape:
                np.copyto(view, image)
            else:
                cv2.resize(image, view.shape[1::-1], dst=view, interpolation=cv2.INTER_AREA)
            written.append(camera_id)
        return written

    def release(self) -> None:
        self.views = {}
        self.memory.close()
        with contextlib.suppress(FileNotFoundError):
            self.memory.unlink()


class _Worker:
    """One preview process, its pipe and its shared frame block (started on first use,
    restarted after a crash)."""

    def __init__(self, params: PreviewParams, nice: int, number: int) -> None:
        self.params = params
        self.nice = nice
        self.number = number
        self.conn: Connection | None = None
        self.process: mp.process.BaseProcess | None = None
        self.sent_setup: dict[str, Any] | None = None
        self.frames: _SharedFrames | None = None

    @property
    def alive(self) -> bool:
        return self.conn is not None and self.process is not None and self.process.is_alive()

    def start(self) -> Connection:
        if self.alive:
            assert self.conn is not None
            return self.conn
        context = mp.get_context("spawn")  # the service has threads: never fork it
        ours, theirs = context.Pipe()
        process = context.Process(
            target=worker_main,
            args=(theirs, self.params, self.nice),
            name=f"stc-preview-{self.number}",
            daemon=True,
        )
        process.start()
        theirs.close()
        if not ours.poll(START_TIMEOUT_S):
            process.terminate()
            raise RuntimeError("the preview worker did not start")
        ours.recv()  # "ready"
        self.conn, self.process, self.sent_setup = ours, process, None
        return ours

    def set_up(self, setup: dict[str, Any]) -> Connection:
        """Send the take's rig (once per take; the worker builds its tables meanwhile) and
        the shared block its frame sets will come in."""
        conn = self.start()
        if self.sent_setup is not setup:
            self._release_frames()
            self.frames = _SharedFrames({c: p.shape for c, p in setup["backgrounds"].items()})
            conn.send(("setup", {**setup, "frames": (self.frames.memory.name, self.frames.layout)}))
            self.sent_setup = setup
        return conn

    def preview(
        self, frame_set: FrameSet, setup: dict[str, Any]
    ) -> tuple[np.ndarray, float, float, str]:
        """(joints, wall s, CPU s, failure) of one frame set (shrunk here, sent, waited for)."""
        conn = self.set_up(setup)
        assert self.frames is not None
        conn.send(("frame", self.frames.write(frame_set)))
        reply: tuple[np.ndarray, float, float, str] = conn.recv()
        return reply

    def _release_frames(self) -> None:
        if self.frames is not None:
            self.frames.release()
            self.frames = None

    def kill(self) -> int | None:
        """Drop a failed process; returns its exit code."""
        code = self.process.exitcode if self.process is not None else None
        if self.process is not None:
            self.process.kill()
        self.conn, self.process = None, None
        return code

    def stop(self, timeout_s: float) -> None:
        if self.conn is not None:
            with contextlib.suppress(OSError):
                self.conn.send(None)
        if self.process is not None:
            self.process.join(timeout_s)
            if self.process.is_alive():
                self.process.terminate()
                self.process.join(timeout_s)
        self._release_frames()


class LivePreview:
    """The preview workers and their feeders, kept across takes (the workers start once).

    on_skeleton : called on a feeder thread with each preview skeleton, in frame order (a
        skeleton that finishes after a newer one was published is dropped as skipped)
    nice : the worker processes' niceness (19: only what the capture leaves)
    workers : preview processes, each previewing the newest frame set when it is free (on
        2 cores one worker reaches about half the rate two reach: docs/preview.md)
    """

    def __init__(
        self,
        on_skeleton: Callable[[PreviewSkeleton], None] = lambda _: None,
        params: PreviewParams | None = None,
        nice: int = WORKER_NICE,
        workers: int = 1,
    ) -> None:
        if workers < 1:
            raise ValueError(f"the live preview needs at least one worker, got {workers}")
        self.on_skeleton = on_skeleton
        self.nice = nice
        self.params = params or PreviewParams()
        self._cond = threading.Condition()
        self._publishing = threading.Lock()
        self._take: _Take | None = None
        self._closed = False
        self._workers = [_Worker(self.params, nice, n) for n in range(workers)]
        self._threads: list[threading.Thread] = []
        self._warm: set[int] = set()
        self._busy = 0
        self._setup: dict[str, Any] = {}
        self.last_error = ""

    # --- the capture's side (cheap) --------------------------------------------------
    def begin(
        self, sequence_id: str, rig: RigConfig, backgrounds: Mapping[str, np.ndarray]
    ) -> None:
        """A take starts: previews of its frame sets from now on (``backgrounds``: the clean
        plates, camera id -> (H, W[, 3]) uint8; without them nothing can be previewed)."""
        if not backgrounds:
            self.last_error = "the rig gives no clean plates: no preview for this take"
            log.warning("sequence %s: %s", sequence_id, self.last_error)
            return
        calibs = camera_calibs(rig)
        sizes = {c.id: preview_size(c, self.params.width) for c in calibs}
        plates = {c: shrink(np.asarray(p), sizes[c]) for c, p in backgrounds.items() if c in sizes}
        facing = rig.actor.facing
        setup = {
            "rig_key": (rig.name, hash(tuple((c.id, c.width, tuple(c.t)) for c in rig.cameras))),
            "cameras": calibs,
            "volume": volume_box(rig),
            "backgrounds": plates,
            "facing": tuple(float(x) for x in facing),
        }
        with self._cond:
            if self._closed:
                return
            self._take = _Take(sequence_id)
            self._setup = setup
            self._cond.notify_all()
        self._ensure_threads()

    def warm_up(self) -> None:
        """Start the worker processes now (in the background), so the first take's preview
        does not wait for their start-up (seconds: the imports)."""
        with self._cond:
            self._warm = set(range(len(self._workers)))
            self._cond.notify_all()
        self._ensure_threads()

    @property
    def busy(self) -> bool:
        """A frame set is being previewed, or waits to be."""
        with self._cond:
            return self._busy > 0 or self._pending()

    @property
    def ready(self) -> bool:
        """Every worker process is running and waiting for frame sets."""
        return all(worker.alive for worker in self._workers)

    def offer(self, frame_set: FrameSet) -> None:
        """The newest frame set of the take (on the trigger loop: keeps a reference only)."""
        now = time.time()
        with self._cond:
            take = self._take
            if take is None:
                return
            take.newest = (frame_set, now)
            take.offered += 1
            self._cond.notify_all()

    def end(self) -> _Take | None:
        """The take is over: frame sets not previewed yet are dropped; returns its counts."""
        with self._cond:
            take, self._take = self._take, None
            self._cond.notify_all()
        return take

    def close(self, timeout_s: float = 5.0) -> None:
        """Stop the feeders and the worker processes."""
        with self._cond:
            self._closed = True
            self._take = None
            self._cond.notify_all()
        for thread in self._threads:
            thread.join(timeout_s)
        for worker in self._workers:
            worker.stop(timeout_s)

    # --- the feeder threads, one per worker --------------------------------------------
    def _ensure_threads(self) -> None:
        with self._cond:
            if self._threads and all(t.is_alive() for t in self._threads):
                return
            self._threads = [
                threading.Thread(
                    target=self._feed, args=(worker,), name=f"preview-feeder-{n}", daemon=True
                )
                for n, worker in enumerate(self._workers)
            ]
            for thread in self._threads:
                thread.start()

    def _feed(self, worker: _Worker) -> None:
        while True:
            with self._cond:
                while not (
                    self._closed
                    or worker.number in self._warm
                    or self._pending()
                    or self._unsent(worker)
                ):
                    self._cond.wait()
                if self._closed:
                    break
                self._warm.discard(worker.number)
                take = self._take
                job = take.newest if take is not None else None
                if take is not None:
                    take.newest = None
                if job is not None:
                    self._busy += 1
                    assert take is not None
                    take.in_flight.add(job[0].trigger_index)
                setup = self._setup
            if take is None or job is None:  # warming up, or a new take's rig to set up
                try:
                    worker.start()
                    if take is not None:
                        worker.set_up(setup)
                except Exception as exc:  # noqa: BLE001 - retried at the next take
                    log.exception("the preview worker did not start")
                    self.last_error = f"{type(exc).__name__}: {exc}"
                    worker.kill()
                    time.sleep(0.5)
                continue
            try:
                self._preview_one(worker, take, job, setup)
            finally:
                with self._cond:
                    self._busy -= 1
                    take.in_flight.discard(job[0].trigger_index)
                    self._cond.notify_all()

    def _preview_one(
        self, worker: _Worker, take: _Take, job: tuple[FrameSet, float], setup: dict[str, Any]
    ) -> None:
        frame_set, captured_at = job
        try:
            joints, compute_s, cpu_s, failure = worker.preview(frame_set, setup)
        except Exception as exc:  # noqa: BLE001 - the preview must never stop a take
            code = worker.kill()
            log.exception("preview worker failed (exit code %s)", code)
            self.last_error = f"{type(exc).__name__}: {exc} (worker exit code {code})"
            time.sleep(0.5)
            return
        index = frame_set.trigger_index
        with self._cond:  # an older set another worker is still on goes out first
            self._cond.wait_for(lambda: min(take.in_flight) >= index, ORDER_WAIT_S)
        # one publisher at a time, checking and publishing together: the skeletons go out in
        # frame order whichever worker finishes first
        with self._publishing:
            with self._cond:  # a take that ended meanwhile still gets its last skeleton
                if failure:
                    take.failed += 1
                    take.failures.append(f"frame {frame_set.trigger_index}: {failure}")
                    return
                if frame_set.trigger_index <= take.last_published:
                    take.late += 1  # another worker published a newer set meanwhile
                    return
                take.previewed += 1
                take.last_published = frame_set.trigger_index
                pending = take.newest is not None
                others = self._busy - 1  # sets other workers are previewing: not skipped
                skipped = take.offered - take.previewed - take.failed - pending - others
            skeleton = PreviewSkeleton(
                sequence_id=take.sequence_id,
                index=frame_set.trigger_index,
                joints=joints,
                captured_at=captured_at,
                published_at=time.time(),
                compute_s=compute_s,
                skipped=max(0, skipped),
                cpu_s=cpu_s,
            )
            try:
                self.on_skeleton(skeleton)
            except Exception:  # noqa: BLE001
                log.exception("preview skeleton not published")

    def _pending(self) -> bool:
        return self._take is not None and self._take.newest is not None

    def _unsent(self, worker: _Worker) -> bool:
        """A take runs whose rig this worker has not been given yet (it builds its look-up
        tables before the first frame set arrives)."""
        return self._take is not None and worker.alive and worker.sent_setup is not self._setup
