"""Silhouettes, meshes and skeletons over the appearance sweep (studios x clothing x bodies).

For every case of ``drivers.sim.appearance_sweep.SWEEP`` (or those named with ``--cases``):
renders the 50-camera rig (``rig_config/sim-50.yaml``) at ``--scale`` for ``--frames``
poses, then, for each compared method, prints the silhouette error per view (|wrong
pixels| / |true person pixels|, median and worst view: the silhouettes
``reconstruct_frame`` meshes), and with ``--mesh`` the reconstruction's surface distance to
the true mesh (or the failure reason) and the skeleton error: the initial skeleton
(``skeleton.initial.initial_skeleton``, one frame, no temporal step) of the reconstructed
mesh against that of the true mesh, mean over the joints found in both (cm).

Methods (``--compare``): ``baseline`` (the colour model alone: any darker pixel of the
plate's hue is a shadow, fixed thresholds, no cross-view filling, no hull check),
``previous`` (the code before the second pass: thresholds in proportion to the noise, floor
vote 1.6 m around the volume with no limit on a pixel's own ratio and no first-pass body,
no trimming), ``plates-only`` (the defaults without the colour-informed carving of
``informative.py``: the code before issue 12's fourth round), ``round4`` (the carving as
issue 12's fourth round left it: one matching supporting colour makes a view
uninformative, no band estimate), ``round5`` (the carving as the fifth round shipped it:
with the band estimate, no test of the colours of the views that see a survivor first),
``view-first`` (the defaults, but only the survivor a view sees first along its ray is
judged: the sixth round's first form), ``round6`` (the sixth round as shipped: no outline
pixels), ``outline-rim`` (the defaults, and ``outline.py``'s plate-like rim pixels
removed too), ``round7`` (the seventh round as shipped: no outline anchor, no shadow
carving, the colour-informed rule on 2 cm voxels at every resolution), ``voxel-2cm`` (the
defaults with the rule's 2 cm voxels at every resolution), ``round8`` (the eighth round as
merged: no boundary step, ``boundary.py``, and the colour-informed rule's hull refusing a
body past the volume), ``rim`` (the defaults with the opt-in boundary step) and ``now``
(the defaults),
all in the same run; both fill across views only
when the unfilled hull collapses, at the tolerances of ``FillParams.collapse_fractions`` in
turn (``pipeline.reconstruction_attempts``). The last lines give, per method, how many frames meet
the issue's targets (<= 1 % per view, <= 0.6 cm, skeleton <= 1.5 cm).

With ``--take N`` (and ``--fps``, ``--start``), each case is instead a take of N frames, and
the measure is the acceptance's: the final skeleton of the product's sequence pipeline from
the reconstructed meshes against the one from the same take's true meshes (MPJPE, the gap of
both to the simulator's joints, the per-joint bias; ``appearance_take.py``).

    python benchmarks/bench_appearance.py [--cases 0 1 2] [--frames 1] [--mesh]
        [--compare plates-only now] [--scale 0.25] [--take 6 --fps 5]
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))  # run as a script: its sibling modules

from benchmarks.appearance_take import (  # noqa: E402
    TakeScore,
    print_joint_table,
    score_take,
    true_mesh_skeleton,
)
from benchmarks.silhouette_classes import CLASSES, classify, feet_region  # noqa: E402
from drivers.config import RigConfig, load_rig  # noqa: E402
from drivers.sim.appearance_sweep import SWEEP, RenderedFrame, SweepCase, render_case  # noqa: E402
from stc_service.jobs.capture_io import camera_calibs, volume_box  # noqa: E402
from stc_service.reconstruction.boundary import BoundaryParams  # noqa: E402
from stc_service.reconstruction.calib import CameraCalib  # noqa: E402
from stc_service.reconstruction.errors import FailureReason, ReconstructionError  # noqa: E402
from stc_service.reconstruction.metrics import surface_distance  # noqa: E402
from stc_service.reconstruction.pipeline import (  # noqa: E402
    FrameMesh,
    ReconstructionParams,
    reconstruct_frame,
    reconstruction_attempts,
    silhouettes_of,
)
from stc_service.skeleton.initial import SURFACE_PARAMS, initial_skeleton  # noqa: E402
from stc_service.skeleton.joints import JOINT_NAMES  # noqa: E402
from stc_service.skeleton.mesh import MeshRejected  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
TIMES_S = (1.0, 2.2, 0.4)
METHODS = (
    "baseline",
    "previous",
    "plates-only",
    "round4",
    "round5",
    "view-first",
    "round6",
    "outline-rim",
    "round7",  # the seventh round as shipped: no anchor, no shadow carving, 2 cm voxels
    "voxel-2cm",  # now, with the colour-informed rule's 2 cm voxels at every scale
    "round8",  # the eighth round as merged: no boundary step, the rule's hull not cut
    "rim",  # now, with the opt-in boundary step (boundary.py)
    "now",
)


def method_params(name: str, now: ReconstructionParams) -> ReconstructionParams:
    """The parameters of a compared method (see the module docstring)."""
    if name == "now":
        return now
    if name == "round6":
        return replace(now, outline=None, boundary=None)
    if name == "round8":
        return replace(now, boundary=None, informative_hull=None)
    if name == "rim":
        return replace(now, boundary=BoundaryParams())
    if name == "voxel-2cm":
        assert now.informative is not None
        return replace(now, informative=replace(now.informative, voxel_px=None))
    if name == "round7":
        assert now.informative is not None and now.outline is not None
        return replace(
            now,
            informative=replace(now.informative, voxel_px=None),
            outline=replace(now.outline, anchor=None),
            shadow_carving=None,
            boundary=None,
        )
    if name == "outline-rim":
        assert now.outline is not None
        return replace(now, outline=replace(now.outline, max_rim_plate_distance=8.0))
    if name == "plates-only":
        return replace(now, informative=None)
    if name == "round4":
        assert now.informative is not None
        return replace(
            now,
            informative=replace(now.informative, matching_fraction=0.0, min_median_band=0.0),
            boundary=None,
        )
    if name == "view-first":
        assert now.informative is not None
        return replace(now, informative=replace(now.informative, view_depth_voxels=2.0))
    if name == "round5":
        assert now.informative is not None
        return replace(
            now,
            informative=replace(now.informative, matching_fraction=0.0, visible_match_fraction=0.0),
            boundary=None,
        )
    if name == "baseline":
        return replace(now, floor_shadow=None, adapt_noise=False, consistency=None, fill=None)
    if name == "previous":
        assert now.floor_shadow is not None and now.fill is not None
        return replace(
            now,
            silhouette=replace(now.silhouette, noise_exponent=1.0),
            floor_shadow=replace(
                now.floor_shadow, margin=1.6, own_ratio_slack=None, body_missed_fraction=None
            ),
            trim=None,
        )
    raise SystemExit(f"unknown method {name!r}; choose from {', '.join(METHODS)}")


def silhouette_errors(
    masks: dict[str, np.ndarray], truth: dict[str, np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """Per view: wrong pixels and missing pixels, as fractions of the true person pixels."""
    wrong, missing = [], []
    for cam, true in truth.items():
        mask = masks.get(cam, np.zeros_like(true))
        area = max(int(true.sum()), 1)
        wrong.append(float((mask ^ true).sum()) / area)
        missing.append(float((true & ~mask).sum()) / area)
    return np.array(wrong), np.array(missing)


def reconstruct(
    frame: RenderedFrame, cameras: tuple[CameraCalib, ...], params: ReconstructionParams
) -> tuple[FrameMesh | ReconstructionError, ReconstructionParams]:
    """The mesh (or the failure) and the parameters of the attempt that made it: the
    attempts of ``reconstruction_attempts`` in turn while the hull collapses."""
    attempts = reconstruction_attempts(params)
    used = attempts[0]
    result: FrameMesh | ReconstructionError
    for used in attempts:
        try:
            result = reconstruct_frame(frame.images, frame.plates, cameras, used)
            break
        except ReconstructionError as exc:
            result = exc
            if exc.reason is not FailureReason.HULL_COLLAPSED:
                break
    return result, used


def reconstruct_with_silhouettes(
    frame: RenderedFrame, cameras: tuple[CameraCalib, ...], params: ReconstructionParams
) -> tuple[FrameMesh | ReconstructionError, dict[str, np.ndarray]]:
    """The mesh (or the failure) and the silhouettes ``reconstruct_frame`` meshed."""
    result, used = reconstruct(frame, cameras, params)
    masks, _ = silhouettes_of(frame.images, frame.plates, cameras, used, {})
    return result, masks


def skeleton_gap(mesh: FrameMesh, frame: RenderedFrame, facing: np.ndarray) -> float:
    """Mean distance (m) of the reconstructed mesh's initial skeleton to the true mesh's,
    over the joints found in both (NaN when either mesh is rejected)."""
    try:
        ours = initial_skeleton(mesh.vertices, mesh.faces, facing=facing).joints
        true = initial_skeleton(frame.vertices, frame.faces, SURFACE_PARAMS, facing=facing).joints
    except MeshRejected:
        return float("nan")
    found = np.isfinite(ours).all(axis=1) & np.isfinite(true).all(axis=1)
    if not found.any():
        return float("nan")
    return float(np.linalg.norm(ours[found] - true[found], axis=1).mean())


def take_sweep(
    args: argparse.Namespace,
    rig: RigConfig,
    cases: list[SweepCase],
    methods: dict[str, ReconstructionParams],
) -> None:
    """``--take N``: per case and method, the take's frames reconstructed, their mean surface
    distance, and the final skeleton from the images against the final skeleton from the
    true meshes (MPJPE, and the gap of both to the simulator's joints); then per method the
    per-joint MPJPE and bias over the cases."""
    cameras = camera_calibs(rig)
    facing = np.asarray(rig.actor.facing, float)
    times = tuple(args.start + k / args.fps for k in range(args.take))
    print(
        f"sim-50 at scale {args.scale}, a take of {args.take} frames at {args.fps:g} fps from "
        f"{args.start:g} s per case (arm-stretch); per method: frames reconstructed, mean "
        "surface distance cm, final skeleton from the images vs from the true meshes: MPJPE "
        "cm, gap to the simulator's joints (images - true meshes) cm, largest bias cm (joint)"
    )
    width = 50
    print(f"{'case':<34}" + "".join(f" | {name:^{width}}" for name in methods))
    scores: dict[str, list[TakeScore]] = {name: [] for name in methods}
    failed: dict[str, int] = {name: 0 for name in methods}
    for case in cases:
        start = time.perf_counter()
        frames = render_case(case, rig, times, fps=args.fps)
        true_meshes = true_mesh_skeleton(frames, facing)
        row = f"{case.label:<34}"
        for name, params in methods.items():
            results = []
            for frame in frames:
                result, _ = reconstruct(frame, cameras, params)
                results.append(None if isinstance(result, ReconstructionError) else result)
            score = score_take(frames, results, true_meshes, facing)
            if score is None:
                failed[name] += 1
                row += f" | {'take failed':^{width}}"
                continue
            scores[name].append(score)
            bias = np.linalg.norm(score.bias, axis=1)
            worst = int(np.argmax(bias))
            mean_cm = 100 * score.distances.mean() if len(score.distances) else float("nan")
            row += (
                f" | {score.reconstructed:2d}/{score.n_frames:<2d} {mean_cm:5.2f}"
                f" {100 * score.mpjpe:6.2f} {100 * score.gap:+6.2f}"
                f" {100 * bias[worst]:5.1f} ({JOINT_NAMES[worst]})"
            )
        print(row + f"   ({time.perf_counter() - start:.0f} s)", flush=True)
    for name, taken in scores.items():
        if not taken:
            print(f"{name}: every take failed ({failed[name]})")
            continue
        mpjpe = np.array([s.mpjpe for s in taken])
        gap = np.array([s.gap for s in taken])
        distances = np.concatenate([s.distances for s in taken])
        print(
            f"\n{name}: takes scored {len(taken)} of {len(taken) + failed[name]}; image-route "
            f"skeleton within 1.5 cm of the true meshes': {int((mpjpe <= 0.015).sum())}, mean "
            f"{100 * mpjpe.mean():.2f} cm (median {100 * np.median(mpjpe):.2f}); gap to the "
            f"simulator's joints mean {100 * gap.mean():+.2f} cm; frames reconstructed "
            f"{sum(s.reconstructed for s in taken)} of {sum(s.n_frames for s in taken)}, "
            f"surface distance mean {100 * distances.mean():.2f} cm"
        )
        print_joint_table(taken)


@dataclass
class Tally:
    """What one method scored over the frames."""

    worst_views: list[float] = field(default_factory=list)
    missing: list[float] = field(default_factory=list)
    extra: list[float] = field(default_factory=list)
    distances: list[float] = field(default_factory=list)
    skeletons: list[float] = field(default_factory=list)
    failures: int = 0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--cases", type=int, nargs="*", default=None, help="SWEEP indices")
    parser.add_argument("--frames", type=int, default=1)
    parser.add_argument("--scale", type=float, default=0.25)
    parser.add_argument("--mesh", action="store_true", help="also the meshes and skeletons")
    parser.add_argument("--compare", nargs="+", default=list(METHODS), choices=METHODS)
    parser.add_argument(
        "--take",
        type=int,
        default=0,
        help="instead of one frame: a take of N frames per case, its sequence skeleton "
        "from the images against the true meshes' (appearance_take.py)",
    )
    parser.add_argument(
        "--rim",
        type=float,
        default=0.0,
        help="also split each view's wrong pixels into those within this many px of the "
        "true outline (and, missing, of the silhouette: a shifted outline) and the rest (at "
        "the feet, elsewhere: blobs, lost parts): median view per class, "
        "printed after the table (silhouette_classes.py)",
    )
    parser.add_argument("--fps", type=float, default=5.0, help="the take's frame rate")
    parser.add_argument("--start", type=float, default=0.0, help="the take's first time, s")
    args = parser.parse_args()
    if args.take and args.take < 3:
        raise SystemExit("--take needs at least 3 frames (the sequence stages)")
    rig = load_rig(REPO / "rig_config" / "sim-50.yaml", render_scale=args.scale)
    cameras = camera_calibs(rig)
    facing = np.asarray(rig.actor.facing, float)
    now = ReconstructionParams(volume=volume_box(rig), refine=None)
    methods = {name: method_params(name, now) for name in args.compare}
    cases = [SWEEP[i] for i in (args.cases if args.cases is not None else range(len(SWEEP)))]
    if args.take:
        take_sweep(args, rig, cases, methods)
        return
    print(
        f"sim-50 at scale {args.scale}, {args.frames} frame(s) per case; per method: "
        "silhouette error % of person pixels (median / worst view, then the median "
        "view's missing - and extra + pixels)"
        + (", surface distance cm, skeleton vs true-mesh skeleton cm" if args.mesh else "")
    )
    width = 45 if args.mesh else 34
    print(f"{'case':<34}" + "".join(f" | {name:^{width}}" for name in methods))
    tallies = {name: Tally() for name in methods}
    classes: list[str] = []
    by_id = {cam.id: cam for cam in cameras}
    for case in cases:
        start = time.perf_counter()
        frames = render_case(case, rig, TIMES_S[: args.frames])
        for k, frame in enumerate(frames):
            row = f"{case.label + f'@{k}':<34}"
            for name, params in methods.items():
                tally = tallies[name]
                result, masks = reconstruct_with_silhouettes(frame, cameras, params)
                wrong, missing = silhouette_errors(masks, frame.masks)
                tally.worst_views.append(float(wrong.max()))
                tally.missing.append(float(np.median(missing)))
                extra = float(np.median(wrong - missing))
                tally.extra.append(extra)
                row += (
                    f" | {100 * np.median(wrong):5.2f} / {100 * wrong.max():5.2f}"
                    f" ({100 * np.median(missing):5.2f} - {100 * extra:5.2f} +)"
                )
                if args.rim > 0:
                    split = np.median(
                        [
                            classify(
                                masks.get(c, np.zeros_like(t)),
                                t,
                                args.rim,
                                feet_region(by_id[c], frame.vertices),
                            ).fractions
                            for c, t in frame.masks.items()
                        ],
                        axis=0,
                    )
                    classes.append(
                        f"{case.label + f'@{k}':<34} {name:<12} "
                        + " ".join(f"{100 * v:6.2f}" for v in split)
                        + f"  {int((wrong <= 0.01).sum()):2d}/{len(wrong)}"
                    )
                if not args.mesh:
                    continue
                if isinstance(result, ReconstructionError):
                    tally.failures += 1
                    row += f" {result.reason.value:>11}"
                    continue
                d = surface_distance(
                    result.vertices,
                    result.faces,
                    frame.vertices,
                    frame.faces,
                    rng=np.random.default_rng(0),
                ).symmetric
                s = skeleton_gap(result, frame, facing)
                tally.distances.append(d)
                tally.skeletons.append(s)
                row += f" {100 * d:5.2f} {100 * s:5.2f}"
            print(row + f"   ({time.perf_counter() - start:.0f} s)", flush=True)
    if classes:
        print(
            f"\nwrong pixels by class, median view, % of the person's (rim: within "
            f"{args.rim:g} px of the true outline and, missing, of the silhouette; feet: "
            "nearer the true mesh's points below 0.15 m than the rest; - missing, + extra), "
            "then the views within 1 %"
        )
        print(f"{'case':<34} {'method':<12} " + " ".join(f"{c:>6}" for c in CLASSES))
        print("\n".join(classes))
    for name, tally in tallies.items():
        n = len(tally.worst_views)
        ok = sum(w <= 0.01 for w in tally.worst_views)
        line = (
            f"{name}: every view <= 1 %: {ok} of {n} frames; median view missing / extra, "
            f"mean over frames: {100 * np.mean(tally.missing):.2f} / "
            f"{100 * np.mean(tally.extra):.2f} %"
        )
        if args.mesh:
            d, s = np.array(tally.distances), np.array(tally.skeletons)
            line += (
                f"; reconstructed {len(d)} of {n} ({tally.failures} failed); "
                f"<= 0.6 cm: {int((d <= 0.006).sum())}, mean "
                f"{100 * d.mean() if len(d) else float('nan'):.2f} cm; skeleton <= 1.5 cm: "
                f"{int((s <= 0.015).sum())}, mean "
                f"{100 * np.nanmean(s) if np.isfinite(s).any() else float('nan'):.2f} cm"
            )
        print(line)


if __name__ == "__main__":
    main()
