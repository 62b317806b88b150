"""Skeleton from reconstructed meshes vs skeleton from the true meshes, same capture.

    .venv/bin/python benchmarks/bench_reconstructed_skeleton.py [--seconds 2 --fps 5]
        [--missing 5] [--action arm-stretch] [--workers 2] [--scale 0.25]
        [--body-shape default --body-shape broad ...]

Records a take on the simulated 50-camera rig (render scale ``--scale``), optionally with
``--missing`` cameras disconnected from the first frame, runs the whole method on the images
(``stc process``) and the skeleton step alone on the simulator's true meshes
(``stc skeleton``), and prints both evaluations against the ground truth and the gap, per
body shape (``--body-shape``, repeatable; the sim's presets): per-joint MPJPE, the per-joint
bias vector in the subject's true body frame (x right hip -> left hip, y forward, z up) and
each bone's length coefficient of variation over the take.  The column "before" is the
skeleton of the same reconstructed meshes with the hull settings before the extremity offsets
(``InitialParams()``: wrists, hands, ankles and feet at their rings; the sequence stages with
``PipelineParams``' defaults, as ``benchmarks/appearance_take.py`` runs them).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))  # run as a script: its sibling modules

from benchmarks.appearance_take import sequence_skeleton  # noqa: E402
from benchmarks.skeleton_protocol import score_cell  # noqa: E402
from stc_service.cli import main as stc  # noqa: E402
from stc_service.export.skeleton_json import read_skeleton  # noqa: E402
from stc_service.jobs.meshes import MeshReading, read_mesh  # noqa: E402
from stc_service.skeleton.initial import InitialParams  # noqa: E402
from stc_service.skeleton.joints import BONES, JOINT_NAMES  # noqa: E402
from stc_service.skeleton.metrics import evaluate  # noqa: E402

REPO = Path(__file__).resolve().parent.parent


def _run(argv: list[str]) -> None:
    with contextlib.redirect_stdout(io.StringIO()):
        code = stc(argv)
    if code != 0:
        raise SystemExit(f"stc {' '.join(argv)} failed with {code}")


def _bias(vector: np.ndarray) -> str:
    return f"({vector[0] * 100:+5.1f} {vector[1] * 100:+5.1f} {vector[2] * 100:+5.1f})"


def run_shape(args: argparse.Namespace, shape: str) -> None:
    """Record, reconstruct and score one body shape; print its tables."""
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
            "--scale",
            str(args.scale),
            "--body-shape",
            shape,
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
        joints = {
            name: read_skeleton(root / f"{name}.json").joints for name in ("images", "true_meshes")
        }
        paths = [root / "images.work" / "meshes" / f"{k:06d}.ply" for k in range(truth.shape[0])]
        meshes = [read_mesh(p, MeshReading()) if p.is_file() else None for p in paths]
        facing = np.array([0.0, 1.0, 0.0])  # sim-50's actor.facing
        joints["before"] = sequence_skeleton(meshes, facing, "hull", InitialParams())
    reports = {name: evaluate(j, truth, args.fps) for name, j in joints.items()}
    cells = {name: score_cell(shape, args.action, j, truth, args.fps) for name, j in joints.items()}
    print(
        f"\n=== {shape}: {args.action}, {truth.shape[0]} frames at {args.fps:g} fps, 50 cameras "
        f"at {args.scale:g}, {len(lost)} missing ({', '.join(lost) or 'none'}) ==="
    )
    print(
        f"{'joint':<16} {'before':>7} {'from images':>12} {'true meshes':>12}   (MPJPE cm)   "
        "bias before / from images / true meshes (x y z cm, body frame)"
    )
    for j, name in enumerate(JOINT_NAMES):
        a = 100 * reports["images"].per_joint_mpjpe[j]
        b = 100 * reports["true_meshes"].per_joint_mpjpe[j]
        c = 100 * reports["before"].per_joint_mpjpe[j]
        print(
            f"{name:<16} {c:7.2f} {a:12.2f} {b:12.2f}   {_bias(cells['before'].bias[j])} "
            f"{_bias(cells['images'].bias[j])} {_bias(cells['true_meshes'].bias[j])}"
        )
    print("bone-length CV over the take (%), from images / true meshes:")
    for k, (parent, child) in enumerate(BONES):
        print(
            f"  {JOINT_NAMES[parent]:>15s}-{JOINT_NAMES[child]:<15s} "
            f"{100 * cells['images'].bone_cv[k]:6.2f} {100 * cells['true_meshes'].bone_cv[k]:6.2f}"
        )
    for name, rep in reports.items():
        bias = np.linalg.norm(cells[name].bias, axis=1)
        cv = cells[name].bone_cv
        print(
            f"{name:<12} MPJPE {100 * rep.mpjpe:.2f} cm  PCK@5cm {100 * rep.pck_5cm:.1f}%  "
            f"completeness {100 * rep.completeness:.0f}%  swaps {rep.swap_rate_arms:.0%}/"
            f"{rep.swap_rate_legs:.0%}  accel {rep.accel_error:.2f} m/s²  largest bias "
            f"{100 * bias.max():.1f} cm ({JOINT_NAMES[int(np.argmax(bias))]}), bone CV mean "
            f"{100 * np.nanmean(cv):.2f} % max {100 * np.nanmax(cv):.2f} %"
        )
    gap = 100 * (reports["images"].mpjpe - reports["true_meshes"].mpjpe)
    before = 100 * (reports["before"].mpjpe - reports["true_meshes"].mpjpe)
    to_true = {
        name: 100 * np.linalg.norm(joints[name] - joints["true_meshes"], axis=2).mean()
        for name in ("before", "images")
    }
    print(
        f"gap (images - true meshes): {gap:+.2f} cm (before {before:+.2f}); from images against "
        f"the true meshes' skeleton: MPJPE {to_true['images']:.2f} cm (before "
        f"{to_true['before']:.2f})"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=2.0)
    parser.add_argument("--fps", type=float, default=5.0)
    parser.add_argument("--missing", type=int, default=0, help="cameras lost from frame 0")
    parser.add_argument("--action", default="arm-stretch")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--scale", type=float, default=0.25, help="render scale of the cameras")
    parser.add_argument(
        "--body-shape", action="append", default=None, help="sim body preset (repeatable)"
    )
    args = parser.parse_args()
    for shape in args.body_shape or ["default"]:
        run_shape(args, shape)


if __name__ == "__main__":
    main()
