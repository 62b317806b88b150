"""Capture throughput on the simulated 50-camera rig: frame sets written per second.

    .venv/bin/python benchmarks/bench_capture.py [--frames 10] [--scale 0.25] [--format png]

Prints the time per frame set split into render+grab and write, the throughput, the
bytes written per frame set and the peak resident memory.
"""

from __future__ import annotations

import argparse
import resource
import tempfile
from pathlib import Path

from drivers.config import load_rig
from drivers.registry import RigOptions
from drivers.rig import Rig
from drivers.sim.scene import SimOptions
from stc_service.capture.session import run_capture
from stc_service.capture.writer import CaptureWriter

REPO = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=10)
    parser.add_argument("--scale", type=float, default=0.25)
    parser.add_argument("--format", choices=("png", "npy"), default="png")
    parser.add_argument("--rig", type=Path, default=REPO / "rig_config" / "sim-50.yaml")
    args = parser.parse_args()

    config = load_rig(args.rig, render_scale=args.scale)
    cam = config.cameras[0]
    print(f"rig {config.name}: {len(config.cameras)} cameras at {cam.width}x{cam.height}")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "cap"
        writer = CaptureWriter(
            out,
            config,
            fps=config.trigger.fps,
            frames_planned=args.frames,
            action="arm-stretch",
            image_format=args.format,
        )
        options = RigOptions(backend_options={"sim": SimOptions()})
        with Rig.from_config(config, options) as rig:
            summary = run_capture(rig, writer, args.frames, fps=1000.0)  # no pacing: max rate
        size = sum(p.stat().st_size for p in (out / "frames").rglob("*") if p.is_file())
    n = summary.frames_written
    print(f"frame sets: {n}  elapsed: {summary.elapsed_s:.2f} s")
    print(f"  render + grab per frame set: {summary.timings['grab_render_s'] / n:.3f} s")
    print(f"  write ({args.format}) per frame set: {summary.timings['write_s'] / n:.3f} s")
    print(f"throughput: {summary.frame_sets_per_s:.2f} frame sets/s")
    print(f"data per frame set: {size / n / 1e6:.1f} MB")
    print(f"peak RSS: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")


if __name__ == "__main__":
    main()
