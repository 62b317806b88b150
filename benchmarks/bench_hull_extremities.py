"""A visual hull's hands, wrists, feet and ankles, before and after ``hull_extremities``.

Two measures, both on sim-50 at ``--scale``, on meshes reconstructed from the simulator's
images with the product's defaults (``bench_appearance.reconstruct``: the attempts of
``reconstruction_attempts``), against the skeleton of the same frames' true meshes (the
surface settings, as ``stc skeleton`` gives them):

* ``--fit``: the training hulls, the default studio, every ``BODY_SHAPES`` body in walk and
  squat (``TRAINING``, three frames a cell, none of them the acceptance's arm-stretch take).
  Per held-out shape and per held-out motion: the initial skeleton's extremity errors with
  the ring placement alone and with offsets fitted on the other cells
  (``fit_extremity_offsets``); then the offsets fitted on every cell (what
  ``HULL_EXTREMITY_OFFSETS`` holds at that scale).
* ``--take`` (default): the acceptance's take (``appearance_take.py``: N frames of
  arm-stretch per sweep case, the sequence pipeline) scored with the hull settings before
  (``InitialParams()``: the rings alone) and after (the product's, ``HULL_PARAMS``), on the
  same reconstructions; per case MPJPE against the true meshes' skeleton, the gap to the
  simulator's joints, the largest bias; then per setting the per-joint MPJPE and bias.

``--cache DIR`` keeps each reconstructed frame (and its true mesh and joints) as an ``.npz``
and reads it back on the next run, so that both measures can be repeated on the same hulls.

    python benchmarks/bench_hull_extremities.py [--take 6 --fps 5 --cases 0 1 2 4 5]
        [--fit] [--scale 0.25] [--cache DIR]
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))  # run as a script: its sibling modules

from benchmarks.appearance_take import (  # noqa: E402
    TakeScore,
    print_joint_table,
    score_take,
    sequence_skeleton,
)
from benchmarks.bench_appearance import reconstruct  # noqa: E402
from drivers.config import RigConfig, load_rig  # noqa: E402
from drivers.sim.appearance_sweep import SWEEP, SweepCase, render_case  # noqa: E402
from stc_service.jobs.capture_io import camera_calibs, volume_box  # noqa: E402
from stc_service.reconstruction.errors import ReconstructionError  # noqa: E402
from stc_service.reconstruction.pipeline import FrameMesh, ReconstructionParams  # noqa: E402
from stc_service.skeleton.hull_extremities import (  # noqa: E402
    KIND_OF,
    ExtremityOffsets,
    correct_extremities,
    fit_extremity_offsets,
)
from stc_service.skeleton.initial import (  # noqa: E402
    HULL_PARAMS,
    SURFACE_PARAMS,
    InitialParams,
    initial_skeleton,
)
from stc_service.skeleton.joints import JOINT_NAMES, N_JOINTS  # noqa: E402
from stc_service.skeleton.mesh import MeshRejected  # noqa: E402

RINGS_ALONE = InitialParams()
"""The hull settings before: the ring placement (what ``initial_skeleton`` gave a hull)."""
TRAINING: tuple[tuple[str, str, float], ...] = (
    # (body shape, action, start s): three frames at 2.5 fps from the start
    ("default", "walk", 0.2),
    ("broad", "squat", 0.2),
    ("short-slim", "walk", 0.4),
    ("tall-male", "squat", 0.4),
    ("tall-male", "walk", 0.6),
    ("short-slim", "squat", 0.6),
    ("broad", "walk", 0.8),
    ("default", "squat", 0.8),
)
TRAINING_FRAMES, TRAINING_FPS = 3, 2.5


@dataclass(frozen=True)
class HullMesh:
    """A reconstructed mesh: vertices (V, 3) float, faces (F, 3) int."""

    vertices: np.ndarray
    faces: np.ndarray


@dataclass(frozen=True)
class CachedFrame:
    """One frame: its reconstruction (None: failed) and the simulator's truth, the true
    mesh (vertices (V, 3) float, faces (F, 3) int) and joints (20, 3) float."""

    mesh: HullMesh | None
    vertices: np.ndarray
    faces: np.ndarray
    joints: np.ndarray


def frames_of(
    case: SweepCase,
    rig: RigConfig,
    times: tuple[float, ...],
    action: str,
    fps: float,
    cache: Path | None,
) -> list[CachedFrame]:
    """The case's frames at ``times``, reconstructed (read from ``cache`` where there)."""
    tag = f"{case.studio}_{case.clothing}_{case.body_shape}_{action}_{fps:g}_{times[0]:g}"
    paths = [None if cache is None else cache / f"{tag}_{k}.npz" for k in range(len(times))]
    if all(p is not None and p.exists() for p in paths):
        return [_read(p) for p in paths if p is not None]
    cameras = camera_calibs(rig)
    params = ReconstructionParams(volume=volume_box(rig), refine=None)
    out = []
    for frame, path in zip(
        render_case(case, rig, times, action=action, fps=fps), paths, strict=True
    ):
        if path is not None and path.exists():
            out.append(_read(path))
            continue
        result, _ = reconstruct(frame, cameras, params)
        mesh = None if isinstance(result, ReconstructionError) else HullMesh(*_mesh(result))
        cached = CachedFrame(mesh, frame.vertices, frame.faces, frame.joints)
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            np.savez(
                path,
                ok=mesh is not None,
                hv=np.zeros((0, 3)) if mesh is None else mesh.vertices,
                hf=np.zeros((0, 3), np.int64) if mesh is None else mesh.faces,
                tv=frame.vertices,
                tf=frame.faces,
                joints=frame.joints,
            )
        out.append(cached)
    return out


def _mesh(result: FrameMesh) -> tuple[np.ndarray, np.ndarray]:
    return result.vertices, result.faces


def _read(path: Path) -> CachedFrame:
    d = np.load(path)
    mesh = HullMesh(d["hv"], d["hf"]) if bool(d["ok"]) else None
    return CachedFrame(mesh, d["tv"], d["tf"], d["joints"])


def take_measure(args: argparse.Namespace, rig: RigConfig, cache: Path | None) -> None:
    """``--take``: the acceptance's takes, the hull settings before against after."""
    facing = np.asarray(rig.actor.facing, float)
    times = tuple(args.start + k / args.fps for k in range(args.take))
    settings = {"before (rings)": RINGS_ALONE, "after (hull extremities)": HULL_PARAMS}
    print(
        f"sim-50 at scale {args.scale:g}, a take of {args.take} frames of arm-stretch at "
        f"{args.fps:g} fps from {args.start:g} s per case; per setting: MPJPE of the final "
        "image-route skeleton against the true meshes' cm, gap to the simulator's joints "
        "(images - true meshes) cm, largest bias cm (joint)"
    )
    print(f"{'case':<34} {'frames':>6} {'surf cm':>7}" + "".join(f" | {n:^38}" for n in settings))
    scores: dict[str, list[TakeScore]] = {name: [] for name in settings}
    for index in args.cases:
        case = SWEEP[index]
        start = time.perf_counter()
        frames = frames_of(case, rig, times, "arm-stretch", args.fps, cache)
        true_meshes = sequence_skeleton([(f.vertices, f.faces) for f in frames], facing, "surface")
        row = f"{case.label:<34}"
        for n, (name, params) in enumerate(settings.items()):
            score = score_take(frames, [f.mesh for f in frames], true_meshes, facing, params)
            if score is None:
                row += f" | {'take failed':^38}"
                continue
            if n == 0:
                surface = 100 * score.distances.mean() if len(score.distances) else np.nan
                row += f" {score.reconstructed:>3}/{score.n_frames:<2} {surface:7.2f}"
            scores[name].append(score)
            bias = np.linalg.norm(score.bias, axis=1)
            worst = int(np.argmax(bias))
            row += (
                f" | {100 * score.mpjpe:6.2f} {100 * score.gap:+6.2f} "
                f"{100 * bias[worst]:5.1f} ({JOINT_NAMES[worst]:<14})"
            )
        print(row + f"   ({time.perf_counter() - start:.0f} s)", flush=True)
    for name, taken in scores.items():
        if not taken:
            continue
        mpjpe = np.array([s.mpjpe for s in taken])
        print(
            f"\n{name}: {len(taken)} takes, within 1.5 cm of the true meshes' skeleton: "
            f"{int((mpjpe <= 0.015).sum())}, MPJPE mean {100 * mpjpe.mean():.2f} cm (range "
            f"{100 * mpjpe.min():.2f}-{100 * mpjpe.max():.2f}), gap mean "
            f"{100 * np.mean([s.gap for s in taken]):+.2f} cm"
        )
        print_joint_table(taken)


EXTREMITY_JOINTS: tuple[int, ...] = tuple(sorted(int(j) for j in KIND_OF))


@dataclass(frozen=True)
class TrainingFrame:
    """One training frame's initial joints (20, 3): the hull's rings, the true mesh's."""

    shape: str
    action: str
    hull: np.ndarray
    true: np.ndarray


def training_frames(rig: RigConfig, cache: Path | None) -> list[TrainingFrame]:
    """Initial skeletons of every ``TRAINING`` frame: the hull with the rings alone, the
    true mesh with the surface settings (NaN where a mesh was rejected or failed)."""
    facing = np.asarray(rig.actor.facing, float)
    out = []
    for shape, action, start in TRAINING:
        times = tuple(start + k / TRAINING_FPS for k in range(TRAINING_FRAMES))
        case = SweepCase("default", "default", shape)
        for frame in frames_of(case, rig, times, action, TRAINING_FPS, cache):
            hull = true = np.full((N_JOINTS, 3), np.nan)
            try:
                true = initial_skeleton(frame.vertices, frame.faces, SURFACE_PARAMS, facing).joints
                if frame.mesh is not None:
                    hull = initial_skeleton(
                        frame.mesh.vertices, frame.mesh.faces, RINGS_ALONE, facing
                    ).joints
            except MeshRejected:
                pass
            out.append(TrainingFrame(shape, action, hull, true))
    return out


def _errors(frames: list[TrainingFrame], offsets: ExtremityOffsets | None) -> np.ndarray:
    """(n, 20) distances, m, of the (corrected) hull joints to the true mesh's."""
    hull = np.stack([f.hull for f in frames])
    if offsets is not None:
        hull = np.stack([correct_extremities(h, offsets) for h in hull])
    return np.linalg.norm(hull - np.stack([f.true for f in frames]), axis=2)


def fit_measure(rig: RigConfig, cache: Path | None) -> None:
    """``--fit``: leave-one-shape-out and leave-one-motion-out, then the fit on all."""
    frames = training_frames(rig, cache)
    names = " ".join(f"{JOINT_NAMES[j]:>12}" for j in EXTREMITY_JOINTS)
    print(
        f"sim-50 at scale {rig.cameras[0].width}px wide, {len(frames)} training frames (default "
        "studio); initial skeleton of the hull against the true mesh's, cm: the extremity "
        "joints' mean and all 20 joints', rings alone -> offsets fitted without the held-out "
        f"group\n{'held out':<22} {'n':>3} {'extremities':>13} {'all joints':>13}   {names}"
    )
    for key in ("shape", "action"):
        for value in sorted({getattr(f, key) for f in frames}):
            held = [f for f in frames if getattr(f, key) == value]
            rest = [f for f in frames if getattr(f, key) != value]
            offsets = fit_extremity_offsets(
                np.stack([f.hull for f in rest]), np.stack([f.true for f in rest])
            )
            before, after = _errors(held, None), _errors(held, offsets)
            ext = (np.nanmean(before[:, EXTREMITY_JOINTS]), np.nanmean(after[:, EXTREMITY_JOINTS]))
            per = " ".join(
                f"{100 * np.nanmean(before[:, j]):5.1f}>{100 * np.nanmean(after[:, j]):4.1f}"
                for j in EXTREMITY_JOINTS
            )
            print(
                f"{key + ' ' + value:<22} {len(held):3d} {100 * ext[0]:5.2f} > {100 * ext[1]:5.2f}"
                f" {100 * np.nanmean(before):5.2f} > {100 * np.nanmean(after):5.2f}   {per}"
            )
    offsets = fit_extremity_offsets(
        np.stack([f.hull for f in frames]), np.stack([f.true for f in frames])
    )
    print(f"fitted on all {len(frames)} frames: {offsets}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--fit", action="store_true", help="the training hulls' fit")
    parser.add_argument("--take", type=int, default=6, help="frames of the acceptance's take")
    parser.add_argument("--fps", type=float, default=5.0)
    parser.add_argument("--start", type=float, default=0.0)
    parser.add_argument("--cases", type=int, nargs="+", default=[0, 1, 2, 4, 5])
    parser.add_argument("--scale", type=float, default=0.25)
    parser.add_argument("--cache", type=Path, default=None, help="keep/read reconstructions")
    args = parser.parse_args()
    if args.take < 3:
        raise SystemExit("--take needs at least 3 frames (the sequence stages)")
    rig = load_rig(REPO / "rig_config" / "sim-50.yaml", render_scale=args.scale)
    cache = None if args.cache is None else args.cache / f"{args.scale:g}"
    if args.fit:
        fit_measure(rig, cache)
    else:
        take_measure(args, rig, cache)


if __name__ == "__main__":
    main()
