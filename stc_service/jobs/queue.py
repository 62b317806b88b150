"""The worker queue: per-frame tasks on Dask as frame sets land, then the sequence task.

::

    with WorkerQueue(ClusterConfig(workers=2)) as queue:          # embedded LocalCluster
        summary = queue.process_capture(capture_dir, out_dir, on_event=print)

    job = queue.start_capture_job(capture_dir, out_dir, fps=15)   # while capture runs:
    job.submit(k)                                                 # returns at once
    job.close_submissions(); summary = job.wait()

Every frame is processed exactly once per job: a frame is submitted under a key fixed by
the job and its index (submitting it again is a no-op), its result is kept by index, and
its files are named by index. A task on a worker that dies is rerun by the scheduler on
another worker (up to ``ClusterConfig.allowed_failures`` deaths per task, then the frame is
recorded as failed); ``retries`` reruns a task that raised. Results go to disk as they
arrive (``outputs.JobOutputs``), so a restarted service can pick up where it stopped
(``reuse_finished``).
"""

from __future__ import annotations

import logging
import queue as thread_queue
import threading
import time
import uuid
import weakref
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from drivers.recording import complete_frames, read_index
from stc_service.export.provenance import Provenance, capture_provenance
from stc_service.jobs import stages
from stc_service.jobs.cluster import ClusterConfig, close_client, open_client
from stc_service.jobs.events import EventCallback, JobEvent, ignore_event
from stc_service.jobs.meshes import list_mesh_files
from stc_service.jobs.outcome import FrameOutcome, failure_summary
from stc_service.jobs.outputs import JobOutputs
from stc_service.jobs.params import PipelineParams
from stc_service.jobs.tasks import frame_task, mesh_task, sequence_task
from stc_service.skeleton.sequence import SkeletonSequence

log = logging.getLogger(__name__)

FrameFunction = Callable[[str, int, str, PipelineParams], FrameOutcome]
"""A per-frame task: (source, index, out_dir, params) -> outcome. ``frame_task`` and
``mesh_task`` are the real ones; any other must follow the same contract (never raise for
a bad frame, write its files atomically by index)."""

POLL_S = 0.2


@dataclass(frozen=True)
class JobSummary:
    """The end of one job.

    ok : the skeleton files were written (some frames may still have failed)
    error : why the sequence could not be finished, or ""
    outcomes : one per frame, by index
    skeleton_paths : stage -> skeleton JSON path (``initial``, ``aligned``, ``final``)
    sequences : stage -> the skeleton sequence itself
    elapsed_s : wall time of the job; sequence_s : of its sequence task
    workers : workers on the cluster at the end
    """

    name: str
    out_dir: Path
    ok: bool
    error: str
    outcomes: tuple[FrameOutcome, ...]
    skeleton_paths: dict[str, Path]
    sequences: dict[str, SkeletonSequence] = field(repr=False)
    elapsed_s: float = 0.0
    sequence_s: float = 0.0
    workers: int = 0

    @property
    def n_frames(self) -> int:
        return len(self.outcomes)

    @property
    def failed(self) -> tuple[FrameOutcome, ...]:
        return tuple(o for o in self.outcomes if not o.ok)

    def seconds_by_stage(self) -> dict[str, float]:
        """Mean seconds per frame of each stage, over the frames that ran it."""
        totals: dict[str, list[float]] = {}
        for outcome in self.outcomes:
            for stage, seconds in outcome.timings.items():
                totals.setdefault(stage, []).append(seconds)
        return {stage: sum(v) / len(v) for stage, v in sorted(totals.items())}

    def cpu_seconds_by_stage(self, statistic: Callable[[list[float]], float]) -> dict[str, float]:
        """``statistic`` (e.g. ``statistics.median``) of each stage's CPU seconds per frame
        on the thread that ran it, over the frames that recorded it."""
        values: dict[str, list[float]] = {}
        for outcome in self.outcomes:
            for stage, seconds in outcome.cpu_s.items():
                values.setdefault(stage, []).append(seconds)
        return {stage: statistic(v) for stage, v in sorted(values.items())}


ENDED = ("finished", "error", "cancelled")


def _outcome_of(future: Any, index: int) -> FrameOutcome | None:
    """The outcome a finished future holds, a failure saying how the task ended, or None
    when its result was lost with a worker and is being computed again."""
    if future.status not in ENDED:
        return None
    if future.status == "cancelled":
        reason = "the task was cancelled on the cluster (scheduler restarted or lost)"
    elif future.status == "error":
        exc = future.exception()
        reason = f"the task failed on the cluster: {type(exc).__name__}: {exc}"
    else:
        try:
            outcome = future.result()
        except Exception as exc:  # noqa: BLE001 -- e.g. the worker holding it just died
            if future.status not in ENDED:
                return None
            reason = f"the result could not be fetched: {type(exc).__name__}: {exc}"
        else:
            if isinstance(outcome, FrameOutcome):
                return outcome
            reason = f"the task returned {type(outcome).__name__}, not a FrameOutcome"
    return FrameOutcome.failure(index, "worker", reason, {}, "")


class SequenceJob:
    """The frames of one sequence on the queue; :meth:`wait` collects them and runs the
    sequence task. ``submit`` may be called from another thread while ``wait`` runs."""

    def __init__(
        self,
        queue: WorkerQueue,
        name: str,
        outputs: JobOutputs,
        fps: float,
        params: PipelineParams,
        on_event: EventCallback,
        task: FrameFunction,
        source_of: Callable[[int], str],
        reuse_finished: bool = False,
        provenance: Provenance | None = None,
    ) -> None:
        if not fps > 0:
            raise ValueError(f"fps must be > 0, got {fps}")
        self.queue = queue
        self.name = name
        self.outputs = outputs
        self.fps = fps
        self.params = params
        self.on_event = on_event
        self._task = task
        self._source_of = source_of
        self._reuse = reuse_finished
        self.provenance = provenance
        """Written into every skeleton JSON of the job (sequence id, calibration identity)."""
        self._run_id = uuid.uuid4().hex[:12]
        self._lock = threading.Lock()
        # indices of frames whose future ended (from Dask's callback thread); -1 only wakes
        self._ended: thread_queue.SimpleQueue[int] = thread_queue.SimpleQueue()
        self._submitted: set[int] = set()
        self._running: dict[int, Any] = {}  # index -> future, until collected
        self._results: dict[int, FrameOutcome] = {}
        self._reused: list[int] = []
        self._closed = False
        self._started = time.monotonic()
        queue.jobs.add(self)

    @property
    def frames_pending(self) -> int:
        """Frames submitted to the cluster whose outcome is not in yet."""
        with self._lock:
            return len(self._running)

    def _reusable(self, index: int) -> FrameOutcome | None:
        stored = self.outputs.read_outcome(index)
        if stored is None or not stored.ok:
            return None
        if stored.mesh_path and not Path(stored.mesh_path).is_file():
            return None
        return stored

    def submit(self, index: int) -> bool:
        """Queue frame ``index``; returns at once. False when it was already queued."""
        with self._lock:
            if self._closed:
                raise RuntimeError(f"job {self.name}: no frames can be added after closing")
            if index in self._submitted:
                return False
            self._submitted.add(index)
            stored = self._reusable(index) if self._reuse else None
            if stored is not None:
                self._results[index] = stored
                self._reused.append(index)
            else:
                future = self.queue.client.submit(
                    self._task,
                    self._source_of(index),
                    index,
                    str(self.outputs.root),
                    self.params,
                    key=f"stc-frame-{self._run_id}-{index:06d}",
                    retries=self.queue.retries,
                    pure=False,
                )
                self._running[index] = future
                self._watch(index, future)
            done, total = len(self._results), len(self._submitted)
        self.on_event(JobEvent("submitted", self.name, index, done, total))
        self._ended.put(-1)
        return True

    def close_submissions(self) -> None:
        """No more frames will come: ``wait`` ends once every queued frame is in."""
        with self._lock:
            self._closed = True
        self._ended.put(-1)

    def _watch(self, index: int, future: Any) -> None:
        # called once, in a Dask thread, when the task has ended in any way
        future.add_done_callback(lambda _f: self._ended.put(index))

    def _collect(self, index: int) -> None:
        with self._lock:
            future = self._running.get(index)
        if future is None:
            return
        outcome = _outcome_of(future, index)
        if outcome is None:  # lost with its worker: the scheduler recomputes it
            self._watch(index, future)
            return
        with self._lock:
            self._running.pop(index, None)
            self._results[index] = outcome
            done, total = len(self._results), len(self._submitted)
        if outcome.ok:
            self.on_event(JobEvent("frame_done", self.name, index, done, total))
        else:
            self.on_event(
                JobEvent("frame_error", self.name, index, done, total, outcome.error, outcome.stage)
            )

    def _report_reused(self) -> None:
        with self._lock:
            reused, self._reused = self._reused, []
            done, total = len(self._results), len(self._submitted)
        for index in reused:
            self.on_event(JobEvent("frame_done", self.name, index, done, total, "reused"))

    def wait(
        self, refresh: Callable[[], bool] | None = None, timeout_s: float | None = None
    ) -> JobSummary:
        """Collect every frame, then run the sequence task and write the skeleton files.

        refresh : called about every 0.2 s while waiting (e.g. to submit frames of a capture
            still recording); returns True once no more frames will come.
        timeout_s : give up (TimeoutError) when the frames are not all in by then.
        """
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            if refresh is not None and refresh():
                self.close_submissions()
                refresh = None
            self._report_reused()
            with self._lock:
                if self._closed and not self._running:
                    break
                pending = len(self._running)
            if deadline is not None and time.monotonic() > deadline:
                raise TimeoutError(f"job {self.name}: {pending} frames not done in time")
            try:
                ended = [self._ended.get(timeout=POLL_S)]
            except thread_queue.Empty:
                continue
            while not self._ended.empty():
                ended.append(self._ended.get())
            for index in ended:
                if index >= 0:
                    self._collect(index)
        return self._finish_sequence()

    def _finish_sequence(self) -> JobSummary:
        with self._lock:
            outcomes = tuple(self._results[k] for k in sorted(self._results))
        self.outputs.remove_stale_temporaries()
        n = len(outcomes)
        self.on_event(JobEvent("sequence_started", self.name, done=n, total=n))
        sequences: dict[str, SkeletonSequence] = {}
        paths: dict[str, Path] = {}
        error = ""
        sequence_start = time.monotonic()
        if self.params.extract_skeleton:
            sequences, paths, error = self._run_sequence_task(outcomes)
        sequence_s = time.monotonic() - sequence_start
        elapsed = time.monotonic() - self._started
        failed = sum(1 for o in outcomes if not o.ok)
        if not error and n and failed == n and not self.params.extract_skeleton:
            error = f"no frame was reconstructed ({failure_summary(outcomes)})"
        summary = JobSummary(
            name=self.name,
            out_dir=self.outputs.root,
            ok=not error,
            error=error,
            outcomes=outcomes,
            skeleton_paths=paths,
            sequences=sequences,
            elapsed_s=elapsed,
            sequence_s=sequence_s,
            workers=self.queue.worker_count(),
        )
        for stage, sequence in sequences.items():
            self.on_event(JobEvent("skeleton", self.name, stage=stage, skeleton=sequence))
        for stage, seconds in summary.seconds_by_stage().items():
            per_frame = f"{stage}_per_frame"
            self.on_event(JobEvent("timing", self.name, stage=per_frame, seconds=seconds))
        self.on_event(JobEvent("timing", self.name, stage="elapsed", seconds=elapsed))
        if error:
            self.on_event(JobEvent("failed", self.name, done=n, total=n, message=error))
        else:
            what = "skeleton" if self.params.extract_skeleton else "meshes"
            message = f"{n - failed}/{n} frames, {what} written to {self.outputs.root}"
            self.on_event(JobEvent("sequence_done", self.name, done=n, total=n, message=message))
        return summary

    def _run_sequence_task(
        self, outcomes: tuple[FrameOutcome, ...]
    ) -> tuple[dict[str, SkeletonSequence], dict[str, Path], str]:
        """Alignment + temporal adjustment on the cluster; (sequences, paths, error)."""
        try:
            future = self.queue.client.submit(
                sequence_task,
                list(outcomes),
                self.fps,
                self.params,
                key=f"stc-sequence-{self._run_id}",
                retries=self.queue.retries,
                pure=False,
            )
            sequences = future.result()
            return sequences, self.outputs.write_sequences(sequences, self.provenance), ""
        except ValueError as exc:
            return {}, {}, str(exc)
        except Exception as exc:  # noqa: BLE001 -- reported as the job's failure
            return {}, {}, f"the sequence task failed: {type(exc).__name__}: {exc}"


class WorkerQueue:
    """Dask client (and embedded cluster) plus the jobs that run on it. Close it when done."""

    def __init__(self, config: ClusterConfig | None = None, *, retries: int = 2) -> None:
        self.config = config or ClusterConfig()
        self.retries = retries
        self.client, self._cluster = open_client(self.config)
        self.jobs: weakref.WeakSet[SequenceJob] = weakref.WeakSet()
        """The jobs started on this queue that are still referenced (running or just done)."""

    @property
    def embedded(self) -> bool:
        return self._cluster is not None

    def worker_count(self) -> int:
        try:
            return len(self.client.scheduler_info(n_workers=-1)["workers"])
        except (OSError, TimeoutError, KeyError, TypeError):
            return 0

    def frames_pending(self) -> int:
        """Frames queued or running on the cluster, over every job of this queue."""
        return sum(job.frames_pending for job in list(self.jobs))

    def warm_up(self) -> dict[str, list[str]]:
        """Import the pipeline's modules on every worker now, so no frame pays for it;
        returns worker -> modules missing there (empty lists when all is installed)."""
        return dict(self.client.run(stages.preload))

    def start_job(
        self,
        name: str,
        out_dir: Path,
        fps: float,
        task: FrameFunction,
        source_of: Callable[[int], str],
        params: PipelineParams | None = None,
        on_event: EventCallback = ignore_event,
        reuse_finished: bool = False,
        provenance: Provenance | None = None,
    ) -> SequenceJob:
        """A job whose frame ``k`` runs ``task(source_of(k), k, out_dir, params)``."""
        params = params or PipelineParams()
        outputs = JobOutputs(Path(out_dir), params.mesh_folder)
        return SequenceJob(
            self,
            name,
            outputs,
            fps,
            params,
            on_event,
            task,
            source_of,
            reuse_finished,
            provenance,
        )

    def start_capture_job(
        self,
        capture_dir: Path,
        out_dir: Path,
        fps: float,
        params: PipelineParams | None = None,
        on_event: EventCallback = ignore_event,
        *,
        name: str | None = None,
        task: FrameFunction = frame_task,
        reuse_finished: bool = False,
    ) -> SequenceJob:
        """A job over the frame sets of a capture; submit them with ``job.submit(k)``. Its
        skeleton files carry the capture rig's calibration identity and, where ``name`` is
        given (the service's sequence id), that as ``sequence_id``."""
        source = str(Path(capture_dir).resolve())
        return self.start_job(
            name or Path(capture_dir).name,
            out_dir,
            fps,
            task,
            lambda _k: source,
            params,
            on_event,
            reuse_finished,
            capture_provenance(Path(capture_dir), name),
        )

    def submit_frame(
        self,
        capture_dir: Path,
        index: int,
        out_dir: Path,
        params: PipelineParams | None = None,
        task: FrameFunction = frame_task,
    ) -> Any:
        """One frame on its own, outside any job: returns the Dask future at once."""
        return self.client.submit(
            task,
            str(Path(capture_dir).resolve()),
            index,
            str(Path(out_dir).resolve()),
            params or PipelineParams(),
            retries=self.retries,
            pure=False,
        )

    def process_capture(
        self,
        capture_dir: Path,
        out_dir: Path,
        on_event: EventCallback = ignore_event,
        *,
        params: PipelineParams | None = None,
        frames: tuple[int, ...] | None = None,
        follow: bool = False,
        reuse_finished: bool = False,
        name: str | None = None,
        task: FrameFunction = frame_task,
        timeout_s: float | None = None,
        follow_stall_s: float = 60.0,
    ) -> JobSummary:
        """Every complete frame set of a capture (or ``frames``) -> meshes, skeleton files.

        follow : the capture may still be recording: keep submitting frame sets as they land
            until its index says it stopped, or no new frame set came for
            ``follow_stall_s`` (a recorder that died leaves ``capturing`` behind).
        """
        capture_dir = Path(capture_dir)
        recorded = read_index(capture_dir)  # CaptureFormatError: not a capture folder
        job = self.start_capture_job(
            capture_dir,
            out_dir,
            recorded.fps,
            params,
            on_event,
            name=name,
            task=task,
            reuse_finished=reuse_finished,
        )
        if frames is not None:
            for index in frames:
                job.submit(index)
            job.close_submissions()
            return job.wait(timeout_s=timeout_s)

        last_new = time.monotonic()

        def refresh() -> bool:
            nonlocal last_new
            ended = not follow or not read_index(capture_dir).recording
            for index in complete_frames(capture_dir):  # after reading the status: none missed
                if job.submit(index):
                    last_new = time.monotonic()
            if not ended and time.monotonic() - last_new > follow_stall_s:
                log.warning(
                    "%s: no new frame set for %.0f s while the index says capturing; "
                    "processing what is there",
                    capture_dir,
                    follow_stall_s,
                )
                return True
            return ended

        return job.wait(refresh=refresh, timeout_s=timeout_s)

    def process_meshes(
        self,
        mesh_dir: Path,
        out_dir: Path,
        fps: float,
        on_event: EventCallback = ignore_event,
        *,
        params: PipelineParams | None = None,
        name: str | None = None,
        indices: tuple[int, ...] | None = None,
        reuse_finished: bool = False,
        timeout_s: float | None = None,
    ) -> JobSummary:
        """A folder of meshes (name order; ``indices`` = their frame numbers, default 0..n-1)
        -> skeleton files in ``out_dir``."""
        files = list_mesh_files(Path(mesh_dir))
        if indices is None:
            indices = tuple(range(len(files)))
        if len(indices) != len(files):
            raise ValueError(f"{len(files)} meshes but {len(indices)} frame indices")
        by_index = {k: str(p.resolve()) for k, p in zip(indices, files, strict=True)}
        job = self.start_job(
            name or Path(mesh_dir).name,
            out_dir,
            fps,
            mesh_task,
            by_index.__getitem__,
            params,
            on_event,
            reuse_finished,
        )
        for index in indices:
            job.submit(index)
        job.close_submissions()
        return job.wait(timeout_s=timeout_s)

    def close(self) -> None:
        close_client(self.client, self._cluster)

    def __enter__(self) -> WorkerQueue:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
