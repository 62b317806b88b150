"""The capture path does not wait for the disk: an append-only index, encoding off the trigger."""

from __future__ import annotations

import json
import statistics
import threading
import time
from pathlib import Path

import numpy as np

from drivers.base import Frame
from drivers.config import RigConfig
from drivers.recording import CaptureLayout, ImageFormat, encode_image, read_index
from drivers.registry import RigOptions
from drivers.replay.camera import replay_rig_config
from drivers.rig import FrameSet, Rig
from stc_service.capture.session import CaptureProgress, run_capture
from stc_service.capture.writer import CaptureWriter
from tests.rigs import small_sim_rig

CAMERAS = ("cam00", "cam01")


def _frame_set(k: int, rng: np.random.Generator) -> FrameSet:
    frames = {
        cam: Frame(
            image=rng.integers(0, 255, (16, 16, 3), dtype=np.uint8),
            camera_id=cam,
            frame_id=k,
            trigger_index=k,
            timestamp_ns=1_700_000_000_000_000_000 + k * 33_333_333 + c,
        )
        for c, cam in enumerate(CAMERAS)
    }
    return FrameSet(k, frames, (), len(CAMERAS) - 1, True)


def test_a_2000_set_index_grows_linearly(tmp_path: Path) -> None:
    n = 2000
    writer = CaptureWriter(
        tmp_path / "cap", _config_of(CAMERAS), fps=30.0, frames_planned=n, image_format="npy"
    )
    layout = CaptureLayout(tmp_path / "cap")
    sizes: list[int] = []
    seen_summary: list[bool] = []
    lock = threading.Lock()

    def stored(frame_set: FrameSet) -> None:
        with lock:
            sizes.append(layout.index_path.stat().st_size)
            seen_summary.append(layout.summary_path.exists())
        if frame_set.trigger_index == n // 2:  # a reader sees exactly the sets in place
            assert read_index(layout.root).frame_indices == tuple(range(n // 2 + 1))

    writer.on_stored = stored
    rng = np.random.default_rng(7)
    for k in range(n):
        writer.write_frame_set(_frame_set(k, rng))
    meta = writer.finish("complete")

    per_set = np.diff(sizes)
    assert len(per_set) == n - 1 and per_set.min() > 0
    # bytes written per frame set are constant: only the digits of the counters grow
    assert per_set.max() - per_set.min() <= 3 * (1 + len(CAMERAS)), (per_set.min(), per_set.max())
    assert np.mean(per_set[-100:]) / np.mean(per_set[:100]) < 1.05
    total = writer.index.bytes_written
    assert total == layout.index_path.stat().st_size and total < 300 * n
    # capture.json is written once, at the end, and holds what the index holds
    assert not any(seen_summary) and layout.summary_path.is_file()
    on_disk = json.loads(layout.summary_path.read_text())
    assert on_disk["frame_count"] == meta["frame_count"] == n
    assert read_index(layout.root).frame_indices == tuple(range(n))
    assert on_disk["frames"][n - 1]["timestamps_ns"]["cam01"] == (
        1_700_000_000_000_000_000 + (n - 1) * 33_333_333 + 1
    )


def _config_of(cameras: tuple[str, ...]) -> RigConfig:
    config = small_sim_rig(n_cameras=len(cameras), scale=0.0625)
    pairs = zip(config.cameras, cameras, strict=True)
    renamed = tuple(c.model_copy(update={"id": cam}) for c, cam in pairs)
    return config.model_copy(update={"cameras": renamed})


def test_a_slow_encoder_does_not_delay_the_trigger(tmp_path: Path) -> None:
    n, fps, sleep_s = 10, 10.0, 0.15
    # the source: a recorded take served by the replay backend (a real rig, fast to grab)
    source = CaptureWriter(tmp_path / "src", _config_of(CAMERAS), fps=fps, frames_planned=n)
    rng = np.random.default_rng(11)
    for k in range(n):
        source.write_frame_set(_frame_set(k, rng))
    source.finish("complete")
    config = replay_rig_config(tmp_path / "src")

    def slow_encode(image: np.ndarray, image_format: ImageFormat) -> bytes:
        time.sleep(sleep_s)  # a disk that takes 0.15 s per image
        return encode_image(image, image_format)

    writer = CaptureWriter(
        tmp_path / "cap", config, fps=fps, frames_planned=n, encoder=slow_encode, encoder_threads=1
    )
    arrivals: list[float] = []
    stored_at_trigger: list[int] = []

    def progress(p: CaptureProgress) -> None:
        arrivals.append(p.elapsed_s)
        stored_at_trigger.append(writer.frames_stored)

    with Rig.from_config(config, RigOptions(replay_dir=tmp_path / "src")) as rig:
        summary = run_capture(rig, writer, n, fps, on_progress=progress)

    period = 1.0 / fps
    # writing a set takes 2 x 0.15 s = 3 periods, yet the trigger kept its period ...
    gaps = np.diff(arrivals)
    assert statistics.median(gaps) < 1.5 * period, gaps
    assert arrivals[-1] - arrivals[0] < (n - 1) * period + 0.5, arrivals
    # ... because the sets queued: at the last trigger most were not yet on disk
    assert stored_at_trigger[-1] <= n // 2, stored_at_trigger
    assert summary.timings["write_s"] > 2 * (arrivals[-1] - arrivals[0])
    # and every one of them was written, with the device timestamps it was served with
    index = read_index(tmp_path / "cap")
    assert summary.frames_written == n and index.frame_indices == tuple(range(n))
    assert [f.timestamps_ns for f in index.frames] == [
        f.timestamps_ns for f in read_index(tmp_path / "src").frames
    ]
