"""The whole per-frame path at full resolution: today's pipeline against the fast path.

    .venv/bin/python benchmarks/bench_fullres.py [--frames 2] [--scale 1.0] [--low-scale 0.25]
        [--profile 30] [--cache /tmp/stc-fullres-cache] [--variants old new new@2 new+png]
        [--baseline-tree /path/to/a/checkout] [--opencv-threads 1]

A short take of the simulated actor (``fullres_cache.TAKE``) is rendered once on all 50
cameras of ``rig_config/sim-50.yaml`` into the cache (rendering is not part of the
per-frame path; later runs reuse it). Then, per frame and in the same run:

* **old**: the frame set decoded from PNG (the capture's default format), reconstructed
  with today's ``ReconstructionParams()`` (refinement on, Poisson), initial skeleton;
* **new**: decoded from raw ``.npy`` frames, ``pipeline.fast_params()`` (coarse-to-fine
  silhouettes, marching cubes, no refinement), initial skeleton;
* **new+png**: the fast path on the PNG frames (what a PNG capture gets);
* **new@N**: the fast path with ``ReconstructionParams.threads = N`` (one frame's views
  and hull points on N threads: the latency of one frame on N idle cores);
* **base** (with ``--baseline-tree``): the fast path of another checkout (a git worktree of
  the commit before a change), run by this script in a subprocess with that checkout first
  on ``PYTHONPATH``: the old code's times beside the new code's, in the same run.

Each variant runs in its own worker process (its peak RSS is its own) and first
reconstructs frame 0 once, untimed (a worker's first frame also pays for imports and
first-use caches; a take has hundreds). The stage table
(decode, silhouettes, hull, refinement, mesh, skeleton, total; wall seconds), the ratio
old/new, the both-ways surface distance to the true mesh, and the initial skeleton's
per-joint error against the simulator's joints (MPJPE; hands and feet apart) are printed;
then the same accuracy at ``--low-scale`` (today's demo: the old path at 0.25 scale).
``--profile N`` prints the top N entries of a cProfile of the new path on frame 0.
``--opencv-threads N`` sets OpenCV's own thread pool in every variant's process (an
embedded Dask worker runs with 1); 0 leaves OpenCV's default (one per core).
The machine's other load counts: figures from a shared machine are only comparable
within one run.
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import io
import os
import pickle
import pstats
import resource
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from fullres_cache import DEFAULT_ROOT, CachedFrame, plates_of, read_views, render_take  # noqa: E402

from stc_service.skeleton.joints import JOINT_NAMES  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
COLUMNS = ("decode", "silhouettes", "hull", "refinement", "mesh", "skeleton", "total", "cpu")
HANDS = ("wrist_left", "hand_left", "wrist_right", "hand_right")
FEET = ("ankle_left", "foot_left", "ankle_right", "foot_right")


@dataclass
class FrameResult:
    name: str
    seconds: dict[str, float]
    surface_cm: float
    worst_cm: float
    joint_error_cm: np.ndarray  # (20,), NaN where not found
    vertices: int
    watertight: bool


@dataclass
class VariantResult:
    variant: str
    scale: float
    frames: list[FrameResult] = field(default_factory=list)
    peak_rss_mb: float = 0.0
    profile: str = ""


def _spec(variant: str) -> tuple[str, int]:
    """``new@2`` -> ("new", 2): the variant and its reconstruction threads."""
    name, _, threads = variant.partition("@")
    return name, int(threads or 1)


def _params(variant: str):  # type: ignore[no-untyped-def]
    from drivers.config import load_rig
    from stc_service.jobs.capture_io import volume_box
    from stc_service.reconstruction.pipeline import ReconstructionParams, fast_params

    name, threads = _spec(variant)
    base = ReconstructionParams(volume=volume_box(load_rig(REPO / "rig_config" / "sim-50.yaml")))
    if threads > 1:  # a baseline checkout may predate the setting: only named when used
        base = replace(base, threads=threads)  # type: ignore[call-arg]
    if name.startswith("new"):
        return fast_params(base)
    if name == "old-norefine":
        return replace(base, refine=None)
    return base


def run_variant(
    variant: str,
    scale: float,
    frames: list[CachedFrame],
    root: Path,
    profile: int,
    opencv_threads: int = 0,
) -> VariantResult:
    """One variant on every frame (runs in a fresh worker process)."""
    import cv2

    from drivers.config import load_rig
    from stc_service.jobs.capture_io import camera_calibs
    from stc_service.reconstruction.metrics import surface_distance
    from stc_service.reconstruction.pipeline import reconstruct_frame
    from stc_service.skeleton.initial import MeshRejected, initial_skeleton

    if opencv_threads > 0:
        cv2.setNumThreads(opencv_threads)
    suffix = ".npy" if _spec(variant)[0] == "new" else ".png"
    cameras = camera_calibs(load_rig(REPO / "rig_config" / "sim-50.yaml", render_scale=scale))
    plates = plates_of(root, scale, suffix)  # once per take, as a worker does
    params = _params(variant)
    out = VariantResult(variant, scale)
    # a warm-up frame, untimed: a worker's first frame also pays for imports and caches
    warm = reconstruct_frame(read_views(frames[0].folder, suffix), plates, cameras, params)
    with contextlib.suppress(MeshRejected):
        initial_skeleton(warm.vertices, warm.faces, facing=(0.0, 1.0, 0.0))
    for k, frame in enumerate(frames):
        profiler = cProfile.Profile() if profile and k == 0 else None
        if profiler is not None:
            profiler.enable()
        cpu = time.process_time()
        t0 = time.perf_counter()
        images = read_views(frame.folder, suffix)
        t1 = time.perf_counter()
        mesh = reconstruct_frame(images, plates, cameras, params)
        t2 = time.perf_counter()
        try:
            skeleton = initial_skeleton(mesh.vertices, mesh.faces, facing=(0.0, 1.0, 0.0))
            joints = np.asarray(skeleton.joints, dtype=float)
        except MeshRejected:
            joints = np.full((20, 3), np.nan)
        t3 = time.perf_counter()
        if profiler is not None:
            profiler.disable()
            text = io.StringIO()
            pstats.Stats(profiler, stream=text).sort_stats("tottime").print_stats(profile)
            out.profile = text.getvalue()
        del images
        seconds = {
            "decode": t1 - t0,
            "silhouettes": mesh.timings.get("silhouettes", 0.0),
            "hull": mesh.timings.get("hull", 0.0),
            "refinement": mesh.timings.get("refinement", 0.0),
            "mesh": mesh.timings.get("poisson", 0.0),
            "skeleton": t3 - t2,
            "total": t3 - t0,
            "cpu": time.process_time() - cpu,
        }
        sd = surface_distance(
            mesh.vertices,
            mesh.faces,
            frame.true_vertices,
            frame.true_faces,
            rng=np.random.default_rng(0),
        )
        error = np.linalg.norm(joints - frame.true_joints, axis=1)
        out.frames.append(
            FrameResult(
                frame.name,
                seconds,
                100 * sd.symmetric,
                100 * sd.worst,
                100 * error,
                len(mesh.vertices),
                mesh.stats.watertight,
            )
        )
    out.peak_rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return out


def in_worker(
    variant: str,
    scale: float,
    frames: list[CachedFrame],
    root: Path,
    profile: int = 0,
    opencv_threads: int = 0,
) -> VariantResult:
    with ProcessPoolExecutor(max_workers=1) as pool:
        return pool.submit(
            run_variant, variant, scale, frames, root, profile, opencv_threads
        ).result()


def in_tree(tree: Path, args: argparse.Namespace) -> VariantResult:
    """The fast path of the checkout at ``tree`` (this script, that ``stc_service``)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "result.pkl"
        command = [sys.executable, str(Path(__file__).resolve()), "--worker-out", str(out)]
        command += ["--frames", str(args.frames), "--scale", str(args.scale)]
        command += ["--cache", str(args.cache), "--opencv-threads", str(args.opencv_threads)]
        env = {**os.environ, "PYTHONPATH": str(tree.resolve())}
        subprocess.run(command, env=env, check=True)
        result: VariantResult = pickle.loads(out.read_bytes())
    result.variant = "base"
    return result


def _mean(values: list[float]) -> float:
    return float(np.mean(values)) if values else float("nan")


def print_table(results: list[VariantResult]) -> None:
    print(f"\n{'variant':<14} {'scale':>5} " + " ".join(f"{c:>11}" for c in COLUMNS))
    for r in results:
        means = [_mean([f.seconds[c] for f in r.frames]) for c in COLUMNS]
        print(f"{r.variant:<14} {r.scale:>5g} " + " ".join(f"{m:11.2f}" for m in means))
    print(
        "(mean wall seconds per frame; cpu = CPU seconds of the whole path, all threads;\n"
        " mesh = Poisson for old, marching cubes for new)"
    )


def print_ratio(before: VariantResult, after: VariantResult) -> None:
    """before/after of the whole per-frame path, wall and CPU seconds."""
    wall = [_mean([f.seconds["total"] for f in r.frames]) for r in (before, after)]
    cpu = [_mean([f.seconds["cpu"] for f in r.frames]) for r in (before, after)]
    print(
        f"ratio {before.variant}/{after.variant}, whole per-frame path: wall "
        f"x{wall[0] / wall[1]:.2f} ({wall[0]:.2f} s -> {wall[1]:.2f} s), CPU "
        f"x{cpu[0] / cpu[1]:.2f} ({cpu[0]:.2f} s -> {cpu[1]:.2f} s)"
    )


def print_accuracy(results: list[VariantResult]) -> None:
    idx = {name: i for i, name in enumerate(JOINT_NAMES)}
    print(
        f"\n{'variant':<14} {'scale':>5} {'surf cm':>8} {'worst cm':>9} {'MPJPE cm':>9} "
        f"{'hands cm':>9} {'feet cm':>8} {'found':>6} {'verts':>7} {'peak RSS MB':>12}"
    )
    for r in results:
        errors = np.array([f.joint_error_cm for f in r.frames])
        hands = errors[:, [idx[j] for j in HANDS]]
        feet = errors[:, [idx[j] for j in FEET]]
        found = np.isfinite(errors).mean()
        print(
            f"{r.variant:<14} {r.scale:>5g} {_mean([f.surface_cm for f in r.frames]):8.2f} "
            f"{max(f.worst_cm for f in r.frames):9.2f} {np.nanmean(errors):9.2f} "
            f"{np.nanmean(hands):9.2f} {np.nanmean(feet):8.2f} {found:6.2f} "
            f"{_mean([f.vertices for f in r.frames]):7.0f} {r.peak_rss_mb:12.0f}"
            + ("" if all(f.watertight for f in r.frames) else "  NOT WATERTIGHT")
        )
    print("per joint (cm, mean over frames):")
    print(
        f"{'joint':<16}" + "".join(f"{r.variant + '@' + format(r.scale, 'g'):>18}" for r in results)
    )
    for name, i in idx.items():
        row = [np.nanmean([f.joint_error_cm[i] for f in r.frames]) for r in results]
        print(f"{name:<16}" + "".join(f"{v:18.2f}" for v in row))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=2)
    parser.add_argument("--scale", type=float, default=1.0)
    parser.add_argument("--low-scale", type=float, default=0.25)
    parser.add_argument("--cache", type=Path, default=DEFAULT_ROOT)
    parser.add_argument("--profile", type=int, default=0, help="top N of the new path's profile")
    parser.add_argument(
        "--variants",
        nargs="+",
        default=["old", "new", "new+png"],
        help="old, old-norefine, new, new@N (N reconstruction threads), new+png",
    )
    parser.add_argument(
        "--baseline-tree",
        type=Path,
        help="a checkout whose fast path runs first, as 'base' (e.g. a worktree of main)",
    )
    parser.add_argument("--opencv-threads", type=int, default=0, help="0: OpenCV's default")
    parser.add_argument("--worker-out", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    frames = render_take(args.cache, args.scale, args.frames)
    if args.worker_out is not None:  # the baseline checkout's run (in_tree)
        import stc_service

        print(f"  base: stc_service from {Path(stc_service.__file__).parent}", flush=True)
        result = run_variant("new", args.scale, frames, args.cache, 0, args.opencv_threads)
        args.worker_out.write_bytes(pickle.dumps(result))
        return
    low = render_take(args.cache, args.low_scale, args.frames) if args.low_scale else []
    cam = 2048 * args.scale, 1088 * args.scale
    print(f"sim-50 take, {len(frames)} frames, 50 views at {cam[0]:.0f}x{cam[1]:.0f}")
    results = []
    if args.baseline_tree is not None:
        results.append(in_tree(args.baseline_tree, args))
        print(f"  base done ({args.baseline_tree})", flush=True)
    for variant in args.variants:
        profile = args.profile if variant == "new" else 0
        results.append(
            in_worker(variant, args.scale, frames, args.cache, profile, args.opencv_threads)
        )
        print(f"  {variant} done", flush=True)
    by_name = {r.variant: r for r in results}
    if low:
        results.append(in_worker("old", args.low_scale, low, args.cache, 0, args.opencv_threads))
        results[-1].variant = "old (demo)"
    print_table(results)
    for before in ("old", "base"):
        for after in [v for v in by_name if v.startswith("new") and v != "new+png"]:
            if before in by_name:
                print_ratio(by_name[before], by_name[after])
    print_accuracy(results)
    for r in results:
        if r.profile:
            print(f"\ncProfile of {r.variant}, frame 0 (by own time):")
            print("\n".join(r.profile.splitlines()[: args.profile + 12]))


if __name__ == "__main__":
    main()
