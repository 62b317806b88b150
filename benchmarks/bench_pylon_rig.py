"""50 emulated Basler cameras through the Rig: sustained frame-set rate, CPU per frame set,
and the capture path's write throughput against the disk's raw sequential write speed.

    .venv/bin/python benchmarks/bench_pylon_rig.py [--frames 20] [--format npy]

The emulator generates its test pattern on the host, so the rates include the emulator's
own CPU; a real rig moves that work to the cameras.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from drivers.config import RigConfig, load_rig
from drivers.pylon.emulator import emulator_serial, present_emulated_cameras
from drivers.rig import Rig
from stc_service.capture.session import run_capture
from stc_service.capture.writer import CaptureWriter

REPO = Path(__file__).resolve().parent.parent


def pylon_rig(width: int, height: int) -> RigConfig:
    base = load_rig(REPO / "rig_config" / "sim-50.yaml", render_scale=width / 2048)
    cameras = tuple(
        c.model_copy(update={"backend": "pylon", "serial": emulator_serial(i), "height": height})
        for i, c in enumerate(base.cameras)
    )
    return base.model_copy(update={"cameras": cameras, "name": f"pylon-emu-{width}"})


def raw_write_mb_s(folder: Path, total_bytes: int, chunk: int = 8 << 20) -> float:
    data = os.urandom(chunk)
    path = folder / "raw.bin"
    start = time.perf_counter()
    with open(path, "wb") as f:
        written = 0
        while written < total_bytes:
            f.write(data)
            written += chunk
        f.flush()
        os.fsync(f.fileno())
    elapsed = time.perf_counter() - start
    path.unlink()
    return written / elapsed / 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--format", choices=("png", "npy"), default="npy")
    args = parser.parse_args()
    present_emulated_cameras(50)

    for width, height in ((1024, 544), (2048, 1088)):
        config = pylon_rig(width, height)
        with Rig.from_config(config, sync_tolerance_ns=100_000_000, grab_timeout_s=5.0) as rig:
            cpu0, t0 = time.process_time(), time.perf_counter()
            sets = list(rig.capture(args.frames, fps=1000.0))  # unpaced: as fast as it goes
            wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
        complete = sum(s.complete for s in sets)
        print(
            f"{width}x{height} x 50 cameras: {args.frames / wall:.2f} frame sets/s sustained, "
            f"CPU {cpu / args.frames * 1e3:.0f} ms per frame set, "
            f"{complete}/{len(sets)} complete"
        )

    config = pylon_rig(1024, 544)
    with tempfile.TemporaryDirectory(dir=REPO) as tmp:
        out = Path(tmp) / "cap"
        writer = CaptureWriter(
            out,
            config,
            fps=15.0,
            frames_planned=args.frames,
            action="bench",
            image_format=args.format,
        )
        with Rig.from_config(config, sync_tolerance_ns=100_000_000, grab_timeout_s=5.0) as rig:
            summary = run_capture(rig, writer, args.frames, fps=1000.0)
        sync_start = time.perf_counter()
        os.sync()  # the raw figure is fsynced too: count the flush of what the writer left
        flush_s = time.perf_counter() - sync_start
        size = sum(p.stat().st_size for p in (out / "frames").rglob("*") if p.is_file())
        capture_mb_s = size / (summary.timings["write_s"] + flush_s) / 1e6
        raw = raw_write_mb_s(Path(tmp), max(size, 256 << 20))
    print(
        f"capture path ({args.format}, 1024x544 x 50): {size / args.frames / 1e6:.1f} MB per "
        f"frame set, {capture_mb_s:.0f} MB/s written; raw sequential write {raw:.0f} MB/s; "
        f"ratio {capture_mb_s / raw:.2f}"
    )


if __name__ == "__main__":
    main()
