"""Time to skeleton: the README's main job (``stc demo``), from the end of the take to the
final skeleton, for several reconstruction paths and render scales in the same run.

    nice .venv/bin/python benchmarks/bench_time_to_skeleton.py \
        [--runs reference@0.25 fast@0.5] [--seconds 2] [--fps 15] [--workers 2]

Each run starts the service (embedded Dask cluster, the simulated 50-camera rig at the
run's scale) in this process, records ``--seconds`` of the action through
``POST /capture`` and waits for the final skeleton, as ``stc demo`` does. The frame sets
are handed to the workers while the take records, so the time after the take is what the
queue still had to do. Printed per run: the frames, the take (POST to the end of the
capture), the time from the end of the take to the final skeleton, the whole, and the final
skeleton's error against the simulator's truth (MPJPE, hands and feet); then each run's
ratio to the first. The machine's load average is printed before and after.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from stc_service.demo import DemoRequest, DemoResult, ServiceThread, run_demo  # noqa: E402
from stc_service.export.skeleton_json import read_skeleton  # noqa: E402
from stc_service.settings import Settings  # noqa: E402
from stc_service.skeleton.joints import JOINT_NAMES  # noqa: E402
from tests.test_api_helpers import free_port  # noqa: E402

HANDS_FEET = [JOINT_NAMES.index(n) for n in JOINT_NAMES if n.startswith(("hand", "foot"))]


def _run(path: str, scale: float, args: argparse.Namespace, tmp: Path) -> tuple[DemoResult, str]:
    out_dir = tmp / f"{path}-{scale:g}"
    settings = Settings(
        data_dir=out_dir / "data",
        rig=REPO / "rig_config" / "sim-50.yaml",
        render_scale=scale,
        reconstruction=path,
        workers=args.workers,
        live_preview=False,
        port=free_port(),
    )
    service = ServiceThread(settings)
    service.start()
    try:
        request = DemoRequest(
            action=args.action, seconds=args.seconds, fps=args.fps, out_dir=out_dir
        )
        result = run_demo(service.url, request, token=None)
    finally:
        service.stop()
    pred = read_skeleton(out_dir / "skeleton.json").joints
    truth = read_skeleton(out_dir / "ground_truth.json").joints
    n = min(len(pred), len(truth))
    error = np.linalg.norm(pred[:n] - truth[:n], axis=-1)  # (T, 20), NaN where not found
    accuracy = (
        f"MPJPE {100 * np.nanmean(error):.2f} cm, hands+feet "
        f"{100 * np.nanmean(error[:, HANDS_FEET]):.2f} cm, found "
        f"{100 * np.isfinite(error).mean():.0f} %"
    )
    return result, accuracy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", nargs="+", default=["reference@0.25", "fast@0.5"])
    parser.add_argument("--action", default="arm-stretch")
    parser.add_argument("--seconds", type=float, default=2.0)
    parser.add_argument("--fps", type=float, default=15.0)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    runs = []
    for run in args.runs:
        path, _, scale = run.partition("@")
        if path not in ("reference", "fast") or not scale:
            parser.error(f"a run is PATH@SCALE with PATH reference or fast, got {run!r}")
        runs.append((path, float(scale)))

    print(f"load average before: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for path, scale in runs:
            result, accuracy = _run(path, scale, args, Path(tmp))
            results.append(result)
            print(
                f"{path:>9} @ {scale:<5g} {result.frames} frames ({result.status}): take "
                f"{result.take_s:.1f} s, end of take -> skeleton {result.after_take_s:.1f} s, "
                f"POST -> skeleton {result.elapsed_s:.1f} s; {accuracy}",
                flush=True,
            )
    first = results[0]
    for (path, scale), result in zip(runs[1:], results[1:], strict=True):
        print(
            f"{path}@{scale:g} / {runs[0][0]}@{runs[0][1]:g}: after the take "
            f"x{result.after_take_s / first.after_take_s:.2f}, whole "
            f"x{result.elapsed_s / first.elapsed_s:.2f}"
        )
    print(f"load average after: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
