"""Time the simulated renderer: one frame set = every camera of the rig, one frame.

Prints, per render scale, the one-time setup (pixel rays through the distortion and the
empty studio, per camera) and the mean time per frame set broken down by stage (rays, cast,
shading, noise), and the peak resident memory of the process that rendered it (each scale
runs in its own process, so the peaks do not mix). Wall times depend on what else runs on
the machine; the CPU time per frame set (all threads) is printed too, for comparison.

    .venv/bin/python benchmarks/bench_render.py                    # scales 0.25 and 1.0
    .venv/bin/python benchmarks/bench_render.py --scales 0.25 --frames 5
"""

from __future__ import annotations

import argparse
import multiprocessing
import resource
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Result:
    scale: float
    cameras: int
    width: int
    height: int
    person_faces: int
    setup_s: float
    frame_s: float
    frame_cpu_s: float
    rays_s: float
    cast_s: float
    shading_s: float
    noise_s: float
    person_pixels: float
    peak_rss_mb: float


def _cameras(rig_path: Path, scale: float):  # type: ignore[no-untyped-def]
    from drivers.config import load_rig

    if rig_path.is_file():
        return load_rig(rig_path, render_scale=scale).cameras
    from drivers.sim.layout import sim_rig

    return sim_rig(50).scaled(scale).cameras


def _person_meshes(frames: int):  # type: ignore[no-untyped-def]
    """The MakeHuman body in the rest pose, walking 3 cm per frame along +y."""
    from drivers.sim.body import BodyModel, Pose, load_body_asset
    from drivers.sim.render import SurfaceMesh

    model = BodyModel(load_body_asset())
    rest = model.identity_pose()
    meshes = []
    for k in range(frames):
        body = model.pose(Pose(np.array([0.0, 0.03 * k, 0.0]), rest.rotations))
        meshes.append(SurfaceMesh(body.vertices, body.faces, body.texcoords, body.material))
    return meshes


def run_scale(scale: float, frames: int, rig_path: str) -> Result:
    from drivers.sim.render import Renderer

    cameras = _cameras(Path(rig_path), scale)
    meshes = _person_meshes(frames + 1)
    renderer = Renderer(cameras, seed=0, noise_sigma=2.0)
    renderer.render(meshes[0], 0)  # builds the per-camera caches
    setup = renderer.timings.setup
    totals = np.zeros(6)
    person_pixels = 0.0
    for k in range(1, frames + 1):
        start, start_cpu = time.perf_counter(), time.process_time()
        _, masks = renderer.render_with_masks(meshes[k], k)
        elapsed, cpu = time.perf_counter() - start, time.process_time() - start_cpu
        t = renderer.timings
        totals += (elapsed, t.rays, t.cast, t.shading, t.noise, cpu)
        person_pixels += float(np.mean([m.mean() for m in masks.values()]))
    mean = totals / frames
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB on Linux
    return Result(
        scale=scale,
        cameras=len(cameras),
        width=cameras[0].width,
        height=cameras[0].height,
        person_faces=len(meshes[0].faces),
        setup_s=setup,
        frame_s=float(mean[0]),
        frame_cpu_s=float(mean[5]),
        rays_s=float(mean[1]),
        cast_s=float(mean[2]),
        shading_s=float(mean[3]),
        noise_s=float(mean[4]),
        person_pixels=person_pixels / frames,
        peak_rss_mb=peak,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scales", type=float, nargs="+", default=[0.25, 1.0])
    parser.add_argument("--frames", type=int, default=3, help="timed frame sets per scale")
    parser.add_argument("--rig", default=str(REPO / "rig_config" / "sim-50.yaml"))
    args = parser.parse_args()
    context = multiprocessing.get_context("spawn")
    for scale in args.scales:
        with context.Pool(1) as pool:
            r = pool.apply(run_scale, (scale, args.frames, args.rig))
        print(
            f"scale {r.scale:g}: {r.cameras} cameras {r.width}x{r.height}, "
            f"person {r.person_faces} faces, {100 * r.person_pixels:.1f}% of the pixels"
        )
        print(f"  setup (once, all cameras): {r.setup_s:7.2f} s")
        print(
            f"  per frame set:             {r.frame_s:7.3f} s  = rays {r.rays_s:.3f} + "
            f"cast {r.cast_s:.3f} + shading {r.shading_s:.3f} + noise {r.noise_s:.3f}"
        )
        print(f"  CPU time per frame set:    {r.frame_cpu_s:7.3f} s  (all threads)")
        print(f"  peak memory (RSS):         {r.peak_rss_mb:7.0f} MB")


if __name__ == "__main__":
    main()
