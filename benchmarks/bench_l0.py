"""L0 adjustment: solve time against T, and the default pipeline beside the paper's form.

    .venv/bin/python benchmarks/bench_l0.py              # timing + corrupted-sequence figures
    .venv/bin/python benchmarks/bench_l0.py --calibrate  # the sweeps behind AdjustParams()

Timing: ``l0_solve`` on 20 noisy piecewise-linear joint trajectories of T = 100 ... 100,000
frames (per-frame weights: one banded factorisation per continuation step); time / T should stay
flat (O(T)). Figures: synthetic motions (``tests/skeleton_synth.py``) at 30 fps with 1 cm
per-axis noise, 10 % of frames with arms or legs swapped, 5 % missing, one garbage frame;
``align_left_right`` then ``adjust_sequence`` with ``AdjustParams()`` and
``AdjustParams.paper()``. Calibration uses seeds 100-102, which the tests do not use.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from skeleton_synth import MOTIONS, corrupt, synth_motion  # noqa: E402

from stc_service.skeleton.align import align_left_right  # noqa: E402
from stc_service.skeleton.l0 import L0Params, l0_solve  # noqa: E402
from stc_service.skeleton.metrics import EvalReport, evaluate  # noqa: E402
from stc_service.skeleton.temporal import AdjustParams, BoneMode, adjust_sequence  # noqa: E402

FPS = 30.0
BONE_MODES: tuple[BoneMode, ...] = ("symmetric", "parent_to_child", "off")


def piecewise_linear(n_frames: int, rng: np.random.Generator, noise: float) -> np.ndarray:
    """joints : (T, 20, 3), straight pieces of about 30 frames plus per-axis noise (m)."""
    n_pieces = max(n_frames // 30, 1)
    knots = np.sort(rng.choice(np.arange(1, max(n_frames, 2)), n_pieces - 1, replace=False))
    velocity = rng.uniform(-0.02, 0.02, (n_pieces, 20, 3))
    piece = np.searchsorted(knots, np.arange(n_frames), side="right")
    path = np.cumsum(velocity[piece], axis=0)
    return path + rng.normal(0.0, noise, path.shape)


def bench_timing(sizes: tuple[int, ...]) -> None:
    variants = (
        ("paper: HQS", L0Params(alpha=1 / 0.05**2, refit=False)),
        ("group+refit", L0Params(alpha=1 / 0.05**2, group_sparse=True, prune=False)),
        ("group+refit+prune", L0Params(alpha=1 / 0.05**2, group_sparse=True)),
    )
    print("L0 solve time, 20 joints x 3 coordinates, per-frame weights: seconds (us per frame)")
    print(f"{'T':>8} {'steps':>6}" + "".join(f"  {name:>22}" for name, _ in variants))
    rng = np.random.default_rng(1)
    for n_frames in sizes:
        joints = piecewise_linear(n_frames, rng, 0.005)
        cells = []
        steps = 0
        for _, params in variants:
            start = time.perf_counter()
            result = l0_solve(joints, params)
            elapsed = time.perf_counter() - start
            steps = result.n_steps
            cells.append(f"  {elapsed:>10.3f} ({1e6 * elapsed / n_frames:>7.1f} us)")
        print(f"{n_frames:>8} {steps:>6}" + "".join(cells))


def corrupted_case(motion: str, seed: int, n_frames: int = 150, noise: float = 0.01):
    rng = np.random.default_rng(seed)
    truth = synth_motion(n_frames, FPS, motion, rng)  # type: ignore[arg-type]
    bad = corrupt(truth, rng, noise, swap_fraction=0.1, missing_fraction=0.05, n_garbage=1)
    clean = corrupt(truth, np.random.default_rng(seed + 1), noise)
    return truth, bad, clean


def row(name: str, report: EvalReport) -> str:
    return (
        f"  {name:<16} MPJPE {100 * report.mpjpe:5.2f} cm  PCK@5 {100 * report.pck_5cm:5.1f}%  "
        f"complete {100 * report.completeness:5.1f}%  swaps {100 * report.swap_rate_arms:4.1f}/"
        f"{100 * report.swap_rate_legs:4.1f}%  accel {report.accel_error:6.2f} m/s²"
    )


def bench_figures(seeds: tuple[int, ...]) -> None:
    print("\nCorrupted 30 fps sequences (1 cm noise, 10% swaps, 5% missing, 1 garbage frame)")
    for motion in MOTIONS:
        for seed in seeds:
            truth, bad, clean = corrupted_case(motion, seed)
            aligned = align_left_right(bad.joints, bad.confidence)
            print(f"{motion}, seed {seed}, {truth.shape[0]} frames")
            print(row("clean input", evaluate(clean.joints, truth, FPS)))
            print(row("corrupted input", evaluate(bad.joints, truth, FPS)))
            print(row("aligned", evaluate(aligned.joints, truth, FPS)))
            for name, params in (("default", AdjustParams()), ("paper", AdjustParams.paper())):
                start = time.perf_counter()
                result = adjust_sequence(aligned.joints, aligned.confidence, params)
                ms = 1e3 * (time.perf_counter() - start) / truth.shape[0]
                print(row(name, evaluate(result.joints, truth, FPS)) + f"  {ms:.2f} ms/frame")


def calibrate() -> None:
    """Sweep one knob at a time around the defaults on seeds 100-102 (not used by the tests)."""
    base = AdjustParams()
    sweeps: dict[str, list[tuple[str, AdjustParams]]] = {
        "outlier_factor": [(str(v), replace(base, outlier_factor=v)) for v in (3.0, 5.0, 8.0)],
        "outlier_floor": [(str(v), replace(base, outlier_floor=v)) for v in (0.03, 0.06, 0.1)],
        "l0_noise_factor": [("no L0", replace(base, l0=None))]
        + [(str(v), replace(base, l0_noise_factor=v)) for v in (1.0, 2.0, 3.0, 5.0, 10.0)],
        "epsilon (paper beta)": [
            (str(v), replace(base, l0=L0Params(group_sparse=True, prune=False, epsilon=v)))
            for v in (0.02, 0.05)
        ],
        "l0 prune": [
            (f"f={v}", replace(base, l0_noise_factor=v, l0=L0Params(group_sparse=True)))
            for v in (0.5, 2.0)
        ],
        "l0 robust (no rejection)": [
            ("robust", replace(base, reject_outliers=False, l0=L0Params(robust=True)))
        ],
        "break_relax (f=10)": [
            (str(v), replace(base, l0_noise_factor=10.0, break_relax=v)) for v in (1.0, 0.3, 0.0)
        ],
        "min_noise": [(str(v), replace(base, min_noise=v)) for v in (0.0005, 0.001, 0.002)],
        "bone_lengths": [(mode, replace(base, bone_lengths=mode)) for mode in BONE_MODES],
        "smoothing": [("off", replace(base, smoothing=False))]
        + [(f"mu={v}", replace(base, smoothing_strength=v)) for v in (1.0, 10.0)],
    }
    noises = (0.0, 0.005, 0.01, 0.02)
    cases = []
    for seed in (100, 101, 102):
        for motion in MOTIONS:
            for noise in noises:
                rng = np.random.default_rng(seed * 7 + int(1000 * noise))
                truth = synth_motion(150, FPS, motion, rng)
                bad = corrupt(truth, rng, noise, 0.1, 0.05, 1)
                aligned = align_left_right(bad.joints, bad.confidence)
                clean = corrupt(truth, rng, noise)
                cases.append((noise, truth, (clean.joints, clean.confidence)))
                cases.append((noise, truth, (aligned.joints, aligned.confidence)))
    print("\nCalibration (mean over 3 seeds x 3 motions x clean/corrupted): MPJPE cm / accel m/s²")
    print(f"{'knob':<26}{'value':<16}" + "".join(f"  noise {100 * n:3.1f} cm   " for n in noises))
    for knob, options in sweeps.items():
        for label, params in options:
            cells = []
            for noise in noises:
                reports = [
                    evaluate(adjust_sequence(j, c, params).joints, truth, FPS)
                    for n, truth, (j, c) in cases
                    if n == noise
                ]
                mpjpe = np.mean([r.mpjpe for r in reports])
                accel = np.mean([r.accel_error for r in reports])
                cells.append(f"  {100 * mpjpe:5.2f} / {accel:5.2f}  ")
            print(f"{knob:<26}{label:<16}" + "".join(cells))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calibrate", action="store_true", help="run the calibration sweeps")
    parser.add_argument(
        "--sizes", type=int, nargs="+", default=[100, 1_000, 10_000, 100_000], help="T values"
    )
    args = parser.parse_args()
    if args.calibrate:
        calibrate()
        return
    bench_timing(tuple(args.sizes))
    bench_figures((0, 1))


if __name__ == "__main__":
    main()
