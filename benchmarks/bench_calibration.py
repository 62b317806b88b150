"""Calibrate the simulated 50-camera rig from its own calibration takes and compare with the
truth (``rig_config/sim-50.yaml``), for the ChArUco route and the SfM route.

Steps (each timed): film a ChArUco take (close-ups of every camera, the board carried
through the volume, the board on the floor), calibrate it; film a static textured scene,
calibrate it by SfM from scratch and by SfM refining the ChArUco lenses; optionally record a
person and reconstruct the skeleton with the true and with the estimated calibration.

Prints, per route, the reprojection RMS and the errors against the truth (camera centres,
rotations, focal lengths, principal points: median / max), both directly in the world
frame the route set up and after a best-fit similarity (the rig's shape alone), and the
acceptance of issue 7 (RMS <= 0.5 px, centres <= 5 mm, rotations <= 0.2 deg, focal <=
0.5 %, every camera). Takes are kept in --work; --reuse skips filming those already there.

    .venv/bin/python benchmarks/bench_calibration.py                      # ~10 min on 2 cores
    .venv/bin/python benchmarks/bench_calibration.py --cameras 12 --carried 16
    .venv/bin/python benchmarks/bench_calibration.py --reuse --mpjpe-frames 6
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
ACCEPT = {"rms_px": 0.5, "centre_m": 0.005, "rotation_deg": 0.2, "focal_rel": 0.005}


def _subset_rig(rig_path: Path, cameras: int, work: Path) -> Path:
    from drivers.config import dump_rig, load_rig

    rig = load_rig(rig_path)
    if cameras >= len(rig.cameras):
        return rig_path
    step = len(rig.cameras) / cameras
    chosen = tuple(rig.cameras[int(k * step)] for k in range(cameras))
    path = work / f"rig-{cameras}.yaml"
    dump_rig(rig.model_copy(update={"cameras": chosen}), path)
    return path


def _print_errors(title: str, estimated, truth) -> dict[str, float]:  # type: ignore[no-untyped-def]
    from stc_service.calibration.compare import aligned, compare_cameras

    direct = compare_cameras(estimated, truth)
    shape = compare_cameras(aligned(estimated, truth), truth)
    print("  " + direct.lines(f"{title}, world frame as calibrated")[0])
    print("  " + shape.lines(f"{title}, after a best-fit similarity")[0])
    return {
        "centre_m": direct.worst("centre_m"),
        "rotation_deg": direct.worst("rotation_deg"),
        "focal_rel": direct.worst("focal_rel"),
        "centre_median_m": direct.median("centre_m"),
        "aligned_centre_m": shape.worst("centre_m"),
    }


def _acceptance(rms: float, worst: dict[str, float]) -> None:
    checks = [
        ("reprojection RMS", rms, ACCEPT["rms_px"], "px", 1.0),
        ("camera centres (max)", worst["centre_m"], ACCEPT["centre_m"], "mm", 1000.0),
        ("rotations (max)", worst["rotation_deg"], ACCEPT["rotation_deg"], "deg", 1.0),
        ("focal lengths (max)", worst["focal_rel"], ACCEPT["focal_rel"], "%", 100.0),
    ]
    for name, value, limit, unit, k in checks:
        verdict = "PASS" if value <= limit else "FAIL"
        print(f"  acceptance {name}: {value * k:.3f} {unit} <= {limit * k:g} {unit}: {verdict}")


def _film(kind: str, rig: Path, out: Path, args: argparse.Namespace) -> None:
    from stc_service.calibration.commands import take_command

    if args.reuse and (out / "calibration_take.json").is_file():
        print(f"{kind} take: reusing {out}")
        return
    start = time.perf_counter()
    summary = take_command(
        rig,
        out,
        scale=args.scale,
        scene="board" if kind == "charuco" else "sfm",
        carried_poses=args.carried,
        closeups_per_camera=args.closeups,
        seed=args.seed,
        supersampling=args.supersampling,
        overwrite=True,
    )
    print(f"{kind} take: {summary.lines()[0]} [{time.perf_counter() - start:.1f} s]")


def _calibrate(kind: str, take: Path, out: Path, **kwargs):  # type: ignore[no-untyped-def]
    from stc_service.calibration.commands import calibrate_command

    start = time.perf_counter()
    summary = calibrate_command(take, out, allow_missing=True, **kwargs)
    elapsed = time.perf_counter() - start
    report = summary.report
    print(
        f"{kind}: {len(report.calibrated)}/{len(report.cameras)} cameras, reprojection RMS "
        f"{report.rms_px:.3f} px, {report.frames} board poses / frame sets "
        f"[{elapsed:.1f} s]"
    )
    used = [c.used for c in report.calibrated]
    if kind == "charuco":
        print(
            f"  sightings per camera: median {np.median(used):.0f}, min {min(used)}; "
            f"floor board seen by {report.floor_cameras} cameras"
        )
    for cam in report.failed:
        print(f"  not calibrated {cam.camera_id}: {cam.reason}")
    for note in report.notes:
        print(f"  {note}")
    return summary


def _mpjpe(true_rig_take: Path, estimated_rig: Path, args: argparse.Namespace) -> None:
    """Record a person with the true rig, reconstruct with both calibrations, compare."""
    from drivers.config import dump_rig, load_rig
    from stc_service.cli import main as stc

    try:
        from stc_service.jobs.commands import process_command
    except ImportError as exc:
        print(f"mpjpe: skipped, the processing pipeline is not available ({exc})")
        return
    work = args.work / "person"
    capture = work / "capture"
    if not (args.reuse and (capture / "capture.json").is_file()):
        stc([
            "capture", "--rig", str(args.rig), "--frames", str(args.mpjpe_frames),
            "--scale", str(args.scale), "-o", str(capture), "--overwrite", "--no-progress",
        ])  # fmt: skip
    estimated = work / "capture-estimated"
    if estimated.exists():
        shutil.rmtree(estimated)
    shutil.copytree(capture, estimated)
    rig = load_rig(capture / "rig.yaml")
    calibrated = load_rig(estimated_rig)
    keep = rig.model_copy(update={"cameras": calibrated.cameras})
    dump_rig(keep, estimated / "rig.yaml")
    results = {}
    for name, folder in (("true", capture), ("estimated", estimated)):
        start = time.perf_counter()
        process_command(folder, work / f"skeleton-{name}.json", progress=False)
        print(f"mpjpe: processed with the {name} calibration [{time.perf_counter() - start:.0f} s]")
        results[name] = json.loads((work / f"skeleton-{name}.json").read_text())

    def joints(doc: dict) -> np.ndarray:  # type: ignore[type-arg]
        return np.array(
            [[j if j is not None else [np.nan] * 3 for j in f["joints"]] for f in doc["frames"]],
            dtype=np.float64,
        )

    a, b = joints(results["true"]), joints(results["estimated"])
    error = np.linalg.norm(a - b, axis=-1)
    print(
        f"mpjpe: final skeleton, estimated vs true calibration: {100 * np.nanmean(error):.2f} cm "
        f"mean, {100 * np.nanmax(error):.2f} cm max over {len(a)} frames "
        f"(acceptance <= 0.5 cm: {'PASS' if np.nanmean(error) <= 0.005 else 'FAIL'})"
    )
    names = results["true"]["joint_names"]
    worst = np.argsort(-np.nanmean(error, axis=0))[:3]
    print(
        "  largest: "
        + ", ".join(f"{names[k]} {100 * np.nanmean(error[:, k]):.1f} cm" for k in worst)
    )
    truth_path = capture / "ground_truth.json"
    if truth_path.is_file():
        truth = joints(json.loads(truth_path.read_text()))
        for name, x in (("true", a), ("estimated", b)):
            e = np.linalg.norm(x - truth[: len(x)], axis=-1)
            print(f"  against the true joints, {name} calibration: {100 * np.nanmean(e):.2f} cm")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rig", type=Path, default=REPO / "rig_config" / "sim-50.yaml")
    parser.add_argument("--scale", type=float, default=0.25)
    parser.add_argument("--cameras", type=int, default=50, help="a subset of the rig")
    parser.add_argument("--carried", type=int, default=40, help="board poses in the volume")
    parser.add_argument("--closeups", type=int, default=2, help="close-ups per camera")
    parser.add_argument("--supersampling", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--work", type=Path, default=Path("/tmp/stc-bench-calibration"))
    parser.add_argument("--reuse", action="store_true", help="reuse takes already in --work")
    parser.add_argument("--skip-sfm", action="store_true")
    parser.add_argument("--mpjpe-frames", type=int, default=0, help="0: skip the skeleton check")
    args = parser.parse_args()

    from drivers.config import load_rig
    from stc_service.calibration.rigio import models_from_rig

    args.work.mkdir(parents=True, exist_ok=True)
    rig_path = _subset_rig(args.rig, args.cameras, args.work)
    args.rig = rig_path
    truth = models_from_rig(load_rig(rig_path, render_scale=args.scale))
    print(f"rig {rig_path.name}: {len(truth)} cameras at scale {args.scale}")

    _film("charuco", rig_path, args.work / "charuco-take", args)
    charuco = _calibrate("charuco", args.work / "charuco-take", args.work / "charuco.yaml")
    worst = _print_errors("charuco", models_from_rig(charuco.rig), truth)
    _acceptance(charuco.report.rms_px, worst)

    if not args.skip_sfm:
        _film("sfm", rig_path, args.work / "sfm-take", args)
        sfm = _calibrate("sfm", args.work / "sfm-take", args.work / "sfm.yaml", method="sfm")
        _print_errors("sfm", models_from_rig(sfm.rig), truth)
        refined = _calibrate(
            "sfm refining the charuco lenses",
            args.work / "sfm-take",
            args.work / "sfm-refined.yaml",
            method="sfm",
            refine=args.work / "charuco.yaml",
        )
        _print_errors("sfm refining charuco", models_from_rig(refined.rig), truth)

    if args.mpjpe_frames > 0:
        _mpjpe(args.work / "charuco-take", args.work / "charuco.yaml", args)


if __name__ == "__main__":
    main()
