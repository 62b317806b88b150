"""Skeleton from reconstructed meshes vs skeleton from the true meshes, same capture.

    .venv/bin/python benchmarks/bench_reconstructed_skeleton.py [--seconds 2 --fps 5]
        [--missing 5] [--action arm-stretch] [--workers 2]

Records a take on the simulated 50-camera rig (scale 0.25), optionally with ``--missing``
cameras disconnected from the first frame, runs the whole method on the images
(``stc process``) and the skeleton step alone on the simulator's true meshes
(``stc skeleton``), and prints both evaluations against the ground truth and the gap.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import tempfile
from pathlib import Path

import numpy as np

from stc_service.cli import main as stc
from stc_service.export.skeleton_json import read_skeleton
from stc_service.skeleton.joints import JOINT_NAMES
from stc_service.skeleton.metrics import evaluate

REPO = Path(__file__).resolve().parent.parent


def _run(argv: list[str]) -> None:
    with contextlib.redirect_stdout(io.StringIO()):
        code = stc(argv)
    if code != 0:
        raise SystemExit(f"stc {' '.join(argv)} failed with {code}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=2.0)
    parser.add_argument("--fps", type=float, default=5.0)
    parser.add_argument("--missing", type=int, default=0, help="cameras lost from frame 0")
    parser.add_argument("--action", default="arm-stretch")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        cap = root / "cap"
        lost = [f"cam{k:02d}" for k in np.linspace(3, 44, args.missing).astype(int)]
        capture = [
            "capture",
            "--rig",
            str(REPO / "rig_config" / "sim-50.yaml"),
            "--action",
            args.action,
            "--seconds",
            str(args.seconds),
            "--fps",
            str(args.fps),
            "--no-progress",
            "-o",
            str(cap),
        ]
        for cam in lost:
            capture += ["--disconnect", f"{cam}@0"]
        _run(capture)
        workers = ["--workers", str(args.workers), "--no-progress"]
        _run(["process", str(cap), "-o", str(root / "images.json"), *workers])
        _run(
            [
                "skeleton",
                str(cap / "meshes"),
                "--fps",
                str(args.fps),
                "-o",
                str(root / "true_meshes.json"),
                *workers,
            ]
        )
        truth = read_skeleton(cap / "ground_truth.json").joints
        reports = {
            name: evaluate(read_skeleton(root / f"{name}.json").joints, truth, args.fps)
            for name in ("images", "true_meshes")
        }
    print(
        f"{args.action}, {truth.shape[0]} frames at {args.fps:g} fps, 50 cameras at 0.25, "
        f"{len(lost)} missing ({', '.join(lost) or 'none'})"
    )
    print(f"{'joint':<16} {'from images':>12} {'true meshes':>12}   (MPJPE cm)")
    for j, name in enumerate(JOINT_NAMES):
        a = 100 * reports["images"].per_joint_mpjpe[j]
        b = 100 * reports["true_meshes"].per_joint_mpjpe[j]
        print(f"{name:<16} {a:12.2f} {b:12.2f}")
    for name, rep in reports.items():
        print(
            f"{name:<12} MPJPE {100 * rep.mpjpe:.2f} cm  PCK@5cm {100 * rep.pck_5cm:.1f}%  "
            f"completeness {100 * rep.completeness:.0f}%  swaps {rep.swap_rate_arms:.0%}/"
            f"{rep.swap_rate_legs:.0%}  accel {rep.accel_error:.2f} m/s²"
        )
    gap = 100 * (reports["images"].mpjpe - reports["true_meshes"].mpjpe)
    print(f"gap (images - true meshes): {gap:+.2f} cm")


if __name__ == "__main__":
    main()
