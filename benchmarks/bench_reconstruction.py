"""Seconds per frame by stage, accuracy and webbing of the reconstruction on the sim rig.

Renders poses of the simulated actor with all cameras of ``rig_config/sim-50.yaml`` at each
``--scale`` (or reads a capture directory with ``--capture``), reconstructs every frame with
and without the photo-consistency refinement, and prints per frame:

* seconds by stage (silhouettes, hull, refinement, poisson, total; wall clock);
* the both-ways mean surface distance to the true posed mesh (cm) and the worst sample;
* webbing: geodesic over straight-line distance, on the mesh, between knee and knee,
  wrist and hip, elbow and spine (per side) — a web between two parts shortens the
  geodesic, so a smaller ratio than the true mesh's means webbing.

Usage::

    python benchmarks/bench_reconstruction.py --scale 0.25 1.0
    python benchmarks/bench_reconstruction.py --capture /tmp/cap   # uses meshes/ as truth
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from stc_service.reconstruction.hull import HullParams
from stc_service.reconstruction.mesh import MeshParams
from stc_service.reconstruction.metrics import geodesic_ratio, surface_distance
from stc_service.reconstruction.pipeline import STAGES, ReconstructionParams, reconstruct_frame

REPO = Path(__file__).resolve().parent.parent
POSES = (("arm-stretch", 0.0), ("arm-stretch", 1.0), ("walk", 0.3), ("walk", 0.9), ("squat", 1.5))
PAIRS = (
    ("knee_left", "knee_right"),
    ("wrist_left", "hip_left"),
    ("wrist_right", "hip_right"),
    ("elbow_left", "spine"),
    ("elbow_right", "spine"),
)


def webbing(vertices: np.ndarray, faces: np.ndarray, joints: dict[str, np.ndarray]) -> list[float]:
    return [geodesic_ratio(vertices, faces, joints[a], joints[b]) for a, b in PAIRS]


def rendered_frames(scale: float, n_frames: int, seed: int):  # type: ignore[no-untyped-def]
    from drivers.config import load_rig
    from drivers.sim.actions import make_action
    from drivers.sim.body import BODY_SHAPES, GT_JOINT_NAMES, BodyModel, load_body_asset
    from drivers.sim.render import Renderer, SurfaceMesh
    from stc_service.jobs.capture_io import camera_calibs

    rig = load_rig(REPO / "rig_config" / "sim-50.yaml", render_scale=scale)
    body = BodyModel(load_body_asset(), BODY_SHAPES["default"])
    start = time.perf_counter()
    renderer = Renderer(rig.cameras, seed=seed)
    plates = {c.id: renderer.clean_plate(c.id) for c in rig.cameras}
    cameras = camera_calibs(rig)
    for k, (action, t) in enumerate(POSES[:n_frames]):
        posed = body.pose(make_action(action, body).pose_at(t))
        mesh = SurfaceMesh(posed.vertices, posed.faces, posed.texcoords, posed.material)
        images = renderer.render(mesh, k)
        if k == 0:
            print(f"  (rendering set-up and first frame: {time.perf_counter() - start:.1f} s)")
        joints = dict(zip(GT_JOINT_NAMES, np.asarray(posed.joints), strict=True))
        yield f"{action}@{t:.1f}s", images, plates, cameras, posed.vertices, posed.faces, joints


def capture_frames(path: Path, n_frames: int):  # type: ignore[no-untyped-def]
    import json

    import open3d as o3d

    from stc_service.jobs.capture_io import Capture

    capture = Capture(path)
    truth_joints: dict[int, dict[str, np.ndarray]] = {}
    truth_file = path / "ground_truth.json"
    if truth_file.is_file():
        data = json.loads(truth_file.read_text())
        for frame in data["frames"]:
            truth_joints[int(frame["index"])] = {
                name: np.asarray(j)
                for name, j in zip(data["joint_names"], frame["joints"], strict=True)
                if j is not None
            }
    for index in capture.frame_indices[:n_frames]:
        frame = capture.frame(index)
        mesh = o3d.io.read_triangle_mesh(str(path / "meshes" / f"{index:06d}.ply"))
        yield (
            f"frame {index}",
            frame.images,
            frame.backgrounds,
            frame.cameras,
            np.asarray(mesh.vertices),
            np.asarray(mesh.triangles),
            truth_joints.get(index, {}),
        )


def run(frames, params: ReconstructionParams, label: str, missing: int = 0) -> None:  # type: ignore[no-untyped-def]
    print(f"\n== {label}")
    header = " ".join(f"{s:>11}" for s in (*STAGES, "total"))
    print(
        f"{'frame':<18} {'variant':<8} {header}   dist cm  worst cm  webbing "
        "(knees, wristL-hip, wristR-hip, elbowL-spine, elbowR-spine)"
    )
    totals: dict[str, list[float]] = {}
    cpu_totals: dict[str, list[float]] = {}
    for name, images, plates, cameras, true_v, true_f, joints in frames:
        if joints:
            truth = webbing(np.asarray(true_v, float), true_f, joints)
            print(
                f"{name:<18} {'truth':<8} {'':>{12 * 5}}                     "
                + " ".join(f"{r:5.2f}" for r in truth)
            )
        variants = [("hull", images, replace(params, refine=None)), ("refined", images, params)]
        if missing:
            rng = np.random.default_rng(len(name))
            gone = set(rng.choice(sorted(images), size=missing, replace=False).tolist())
            fewer = {k: v for k, v in images.items() if k not in gone}
            variants.append((f"miss{missing}", fewer, params))
        for variant, views, p in variants:
            cpu = time.process_time()
            result = reconstruct_frame(views, plates, cameras, p)
            cpu = time.process_time() - cpu
            sd = surface_distance(
                result.vertices, result.faces, true_v, true_f, rng=np.random.default_rng(0)
            )
            totals.setdefault(variant, []).append(result.timings["total"])
            cpu_totals.setdefault(variant, []).append(cpu)
            times = " ".join(f"{result.timings.get(s, 0.0):11.2f}" for s in (*STAGES, "total"))
            web = webbing(result.vertices, result.faces, joints) if joints else []
            print(
                f"{name:<18} {variant:<8} {times}   {100 * sd.symmetric:7.2f}  "
                f"{100 * sd.worst:8.2f}  "
                + " ".join(f"{r:5.2f}" for r in web)
                + ("" if result.stats.watertight else "  NOT WATERTIGHT")
            )
    for variant, values in totals.items():
        if values:
            print(
                f"mean seconds per frame, {variant}: {np.mean(values):.2f} wall, "
                f"{np.mean(cpu_totals[variant]):.2f} CPU (all threads)"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scale", type=float, nargs="+", default=[0.25])
    parser.add_argument("--frames", type=int, default=len(POSES))
    parser.add_argument("--capture", type=Path, default=None, help="read this capture instead")
    parser.add_argument("--voxel", type=float, default=None, help="hull voxel (m)")
    parser.add_argument("--depth", type=int, default=None, help="Poisson depth")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--missing", type=int, default=5, help="also run with N views gone")
    args = parser.parse_args()
    params = ReconstructionParams()
    if args.voxel:
        params = replace(params, hull=HullParams(voxel_size=args.voxel))
    if args.depth:
        params = replace(params, mesh=MeshParams(poisson_depth=args.depth))
    if args.capture is not None:
        run(
            capture_frames(args.capture, args.frames),
            params,
            f"capture {args.capture}",
            args.missing,
        )
        return
    for scale in args.scale:
        run(
            rendered_frames(scale, args.frames, args.seed),
            params,
            f"sim-50, scale {scale}",
            args.missing,
        )


if __name__ == "__main__":
    main()
