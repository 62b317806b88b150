"""The live preview during a capture on the simulated 50-camera rig, against the same
capture without it, in one run.

    .venv/bin/python benchmarks/bench_preview.py [--frames 20] [--fps 15] [--scale 0.125]
        [--workers 2] [--replay]

``--replay`` records a take of the simulated rig once (cached in ``--replay-dir``) and then
runs both captures on the replay backend: the same 50 cameras and images, but served from
disk, so the cameras do not render on the host's CPU as the simulator's do (a real rig's
cameras cost the host only the transfer).

Prints, for the capture without and with the preview: frame sets written, the trigger
loop's frame sets per second and the views dropped; for the preview: skeletons per second
of the take, the worker's seconds per skeleton (its capacity alone), the age of each
skeleton when published (capture -> skeleton), the frame sets skipped, and the MPJPE of
each skeleton against the simulator's truth (over the joints it found). The ratio of the
capture rates (with / without) is the preview's cost to the take. The load average of the
machine is printed before and after: it is shared, and every figure depends on it.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from drivers.config import RigConfig, load_rig
from drivers.recording import ImageFormat
from drivers.registry import RigOptions
from drivers.replay.camera import replay_rig_config
from drivers.rig import Rig
from stc_service.capture.preview import LivePreview, PreviewSkeleton
from stc_service.capture.session import CaptureProgress, CaptureSummary, run_capture
from stc_service.capture.writer import CaptureWriter
from stc_service.reconstruction.preview import PreviewParams

REPO = Path(__file__).resolve().parent.parent


def _capture(
    rig: Rig,
    config: RigConfig,
    out: Path,
    frames: int,
    fps: float,
    preview: LivePreview | None,
    image_format: ImageFormat = "png",
    action: str = "arm-stretch",
) -> CaptureSummary:
    writer = CaptureWriter(
        out, config, fps=fps, frames_planned=frames, action=action, image_format=image_format
    )

    def on_progress(progress: CaptureProgress) -> None:
        if preview is not None and progress.last_frame_set is not None:
            preview.offer(progress.last_frame_set)

    return run_capture(rig, writer, frames, fps, on_progress=on_progress)


def _record_once(
    config: RigConfig, out: Path, frames: int, fps: float, image_format: ImageFormat, action: str
) -> None:
    """A take of the simulated rig into ``out``, unless a complete one is there already."""
    if (out / "capture.json").exists() and (out / "ground_truth.json").exists():
        return
    with Rig.from_config(config) as rig, tempfile.TemporaryDirectory(dir=out.parent) as tmp:
        rig.prepare_take(action)
        _capture(rig, config, Path(tmp) / "take", frames, fps, None, image_format, action)
        shutil.rmtree(out, ignore_errors=True)
        (Path(tmp) / "take").rename(out)


def _recorded_truth(capture_dir: Path, indices: set[int]) -> dict[int, np.ndarray]:
    """trigger index -> (20, 3) true joints, from a recorded sim take's ground_truth.json."""
    frames = json.loads((capture_dir / "ground_truth.json").read_text())["frames"]
    return {f["index"]: np.asarray(f["joints"]) for f in frames if f["index"] in indices}


def _line(name: str, summary: CaptureSummary) -> str:
    drops = sum(summary.missing_views.values())
    rate = summary.frames_written / summary.timings["trigger_s"]
    return (
        f"{name:<16} {summary.frames_written:>4} frame sets  {rate:6.2f} sets/s  "
        f"{drops:>3} views dropped  {summary.elapsed_s:6.2f} s"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--fps", type=float, default=15.0)
    parser.add_argument("--scale", type=float, default=0.125, help="render scale of sim-50")
    parser.add_argument("--width", type=int, default=512, help="preview image width")
    parser.add_argument("--nice", type=int, default=19, help="the preview worker's niceness")
    parser.add_argument("--action", default="arm-stretch", help="sim action of the take")
    parser.add_argument("--workers", type=int, default=2, help="preview worker processes")
    parser.add_argument("--replay", action="store_true", help="replay a recorded sim take")
    parser.add_argument("--replay-dir", type=Path, default=None, help="cache of the sim take")
    parser.add_argument(
        "--format",
        choices=("png", "npy"),
        default="npy",
        help="image files written (and replayed): PNG encoding alone costs ~3 ms a view here",
    )
    args = parser.parse_args()

    config = load_rig(REPO / "rig_config" / "sim-50.yaml", render_scale=args.scale)
    options = RigOptions()
    replayed: Path | None = None
    if args.replay:
        replayed = args.replay_dir or Path(tempfile.gettempdir()) / (
            f"stc-preview-replay-{args.action}-{args.scale:g}-{args.frames + 2}-{args.fps:g}-"
            f"{args.format}"
        )
        _record_once(config, replayed, args.frames + 2, args.fps, args.format, args.action)
        config = replay_rig_config(replayed)
        options = RigOptions(replay_dir=replayed)
    cam = config.cameras[0]
    print(
        f"rig {config.name}: {len(config.cameras)} cameras at {cam.width}x{cam.height}; "
        f"{args.frames} frame sets asked at {args.fps:g} fps; preview at {args.width} px, "
        f"nice {args.nice}, {args.workers} worker(s), {args.format} files; cameras: "
        + (f"replay of {replayed}" if replayed else "simulated (rendering on this host)")
    )
    load_before = os.getloadavg()
    skeletons: list[PreviewSkeleton] = []
    lock = threading.Lock()

    def collect(skeleton: PreviewSkeleton) -> None:
        with lock:
            skeletons.append(skeleton)

    preview = LivePreview(
        collect, PreviewParams(width=args.width), nice=args.nice, workers=args.workers
    )
    preview.warm_up()
    with tempfile.TemporaryDirectory() as tmp:
        if replayed is not None:  # read every file once: neither take pays the cold cache
            with Rig.from_config(config, options) as rig:
                _capture(rig, config, Path(tmp) / "cache", args.frames, args.fps, None, args.format)
        while not preview.ready:  # the workers' start-up is not the take's
            time.sleep(0.1)
        with Rig.from_config(config, options) as rig:  # a replay starts from its first set
            rig.prepare_take(args.action)
            if replayed is None:  # the simulator builds its views on the first frame sets
                _capture(rig, config, Path(tmp) / "warm-up", 2, args.fps, None, args.format)
            cpu_start = time.process_time()
            without = _capture(
                rig, config, Path(tmp) / "off", args.frames, args.fps, None, args.format
            )
            capture_cpu_s = time.process_time() - cpu_start
        with Rig.from_config(config, options) as rig:
            rig.prepare_take(args.action)
            if replayed is None:
                _capture(rig, config, Path(tmp) / "warm-up-2", 2, args.fps, None, args.format)
            preview.begin("bench", config, rig.clean_plates())
            with_preview = _capture(
                rig, config, Path(tmp) / "on", args.frames, args.fps, preview, args.format
            )
            while preview.busy:
                time.sleep(0.05)
            take = preview.end()
            indices = {s.index for s in skeletons}
            truth: dict[int, np.ndarray] = {}
            if replayed is None:
                for k in indices:
                    known = rig.ground_truth(k)
                    assert known is not None
                    truth[k] = known.joints
            else:
                truth = _recorded_truth(replayed, indices)
    preview.close()
    load_after = os.getloadavg()

    print(_line("without preview", without))
    print(_line("with preview", with_preview))
    print(
        f"the capture process without the preview: {capture_cpu_s / without.frames_written:.3f}"
        f" CPU s per frame set, {capture_cpu_s / without.timings['trigger_s']:.2f} of the "
        f"{os.cpu_count()} cores while it records"
    )
    rate_off = without.frames_written / without.timings["trigger_s"]
    rate_on = with_preview.frames_written / with_preview.timings["trigger_s"]
    print(f"capture rate with / without preview: {rate_on / rate_off:.3f}")
    n = len(skeletons)
    seconds = with_preview.timings["trigger_s"]
    errors = []
    found = []
    for s in skeletons:
        true = truth[s.index]
        ok = np.isfinite(s.joints).all(axis=1)
        found.append(int(ok.sum()))
        errors.append(float(np.linalg.norm(s.joints[ok] - true[ok], axis=1).mean()))
    compute = np.array([s.compute_s for s in skeletons])
    cpu = np.array([s.cpu_s for s in skeletons])
    age = np.array([s.age_s for s in skeletons])
    failed = take.failed if take is not None else 0
    late = take.late if take is not None else 0
    print(
        f"preview: {n} skeletons of {with_preview.frames_written} frame sets in {seconds:.2f} s "
        f"= {n / seconds:.2f} skeletons/s; {failed} failed, "
        f"{with_preview.frames_written - n - failed} skipped ({late} of them finished after "
        "a newer set's skeleton)"
    )
    if n:
        print(
            f"  worker: {compute.mean():.3f} s per skeleton (median {np.median(compute):.3f}) "
            f"= {1 / compute.mean():.2f} skeletons/s alone"
        )
        print(
            f"  worker CPU: {cpu.mean():.3f} s per skeleton = {1 / cpu.mean():.2f} skeletons/s "
            "on one idle core"
        )
        print(f"  age when published: mean {age.mean():.3f} s, max {age.max():.3f} s")
        e = np.array(errors) * 100
        print(
            f"  MPJPE vs truth: mean {e.mean():.2f} cm, max {e.max():.2f} cm; joints found "
            f"min {min(found)} / 20, mean {np.mean(found):.1f}"
        )
    if take is not None and take.failures:
        print("  failures:", "; ".join(take.failures[:3]))
    print(
        "load average (1, 5, 15 min): before "
        + " ".join(f"{x:.1f}" for x in load_before)
        + ", after "
        + " ".join(f"{x:.1f}" for x in load_after)
        + f" on {os.cpu_count()} cores"
    )


if __name__ == "__main__":
    main()
