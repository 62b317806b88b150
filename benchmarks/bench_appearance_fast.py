"""The appearance sweep on the fast path (``fast_params``) against the reference path.

For every case of ``drivers.sim.appearance_sweep.SWEEP`` (or those named with ``--cases``):
renders the 50-camera rig at ``--scale`` (0.5: the fast path's own scale) for ``--frames``
poses and reconstructs each frame with every compared method, in the same run:

* ``reference``: the defaults (``ReconstructionParams``, no photo-consistency refinement,
  as ``bench_appearance.py``'s ``now``): whole-image silhouettes with every appearance step;
* ``fast-before``: ``fast_params()`` with ``CoarseToFineParams.redo_where_views_disagree``
  off: the windowed silhouettes whatever the views say (the fast path before this change);
* ``fast``: ``fast_params()`` as it is: the windows, made again on the whole images where
  the colour-informed step's band gate opens on them (``fast_appearance.py``).

Per case and method it prints whether the frame reconstructs (or its failure reason), the
silhouette error of the silhouettes the mesh was made from (median / worst view wrong %
of the true person pixels, then the median view's missing - and extra + %, as
``bench_appearance.silhouette_errors`` counts them), the surface distance to the true mesh
(cm, both ways), the CPU seconds of the frame's reconstruction (all attempts of the fill
ladder, scoring excluded; the first case's frame is reconstructed once on the fast path
first, untimed, to build what a worker keeps across frames) and, for the fast path,
whether the windows were redone. The last lines give each method's totals and the CPU
ratio to ``fast-before`` measured in this run.

    python benchmarks/bench_appearance_fast.py [--cases 0 2] [--scale 0.5] [--frames 1]
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_appearance import REPO, TIMES_S, silhouette_errors  # noqa: E402

from drivers.config import load_rig  # noqa: E402
from drivers.sim.appearance_sweep import SWEEP, RenderedFrame, render_case  # noqa: E402
from stc_service.jobs.capture_io import camera_calibs, volume_box  # noqa: E402
from stc_service.reconstruction.calib import CameraCalib  # noqa: E402
from stc_service.reconstruction.errors import FailureReason, ReconstructionError  # noqa: E402
from stc_service.reconstruction.metrics import surface_distance  # noqa: E402
from stc_service.reconstruction.pipeline import (  # noqa: E402
    FrameMesh,
    ReconstructionParams,
    _redo_on_whole_images,
    fast_params,
    reconstruct_frame,
    reconstruction_attempts,
    silhouettes_of,
    windowed_silhouettes,
)

METHODS = ("reference", "fast-before", "fast")


def method_params(name: str, reference: ReconstructionParams) -> ReconstructionParams:
    """The parameters of a compared method (see the module docstring)."""
    if name == "reference":
        return reference
    fast = fast_params(reference)
    assert fast.coarse_to_fine is not None
    if name == "fast-before":
        return replace(
            fast, coarse_to_fine=replace(fast.coarse_to_fine, redo_where_views_disagree=False)
        )
    return fast


def used_silhouettes(
    frame: RenderedFrame, cameras: tuple[CameraCalib, ...], params: ReconstructionParams
) -> tuple[dict[str, np.ndarray], bool]:
    """The silhouettes one reconstruction attempt meshes (camera id -> (H, W) bool) and
    whether the fast path redid its windows on the whole images."""
    if params.coarse_to_fine is not None and params.fill is None:
        windows = windowed_silhouettes(frame.images, frame.plates, cameras, params, {})
        if not _redo_on_whole_images(frame.images, frame.plates, cameras, windows, params):
            return {cam_id: w.full_mask() for cam_id, w in windows.items()}, False
        return silhouettes_of(frame.images, frame.plates, cameras, params, {})[0], True
    return silhouettes_of(frame.images, frame.plates, cameras, params, {})[0], False


def reconstruct_timed(
    frame: RenderedFrame, cameras: tuple[CameraCalib, ...], params: ReconstructionParams
) -> tuple[FrameMesh | ReconstructionError, ReconstructionParams, float]:
    """The mesh (or the failure), the attempt that gave it, and the CPU seconds of all
    attempts (``reconstruct_frame``'s fill ladder, one attempt at a time)."""
    start = time.process_time()
    result: FrameMesh | ReconstructionError
    attempts = reconstruction_attempts(params)
    used = attempts[0]
    for used in attempts:
        try:
            result = reconstruct_frame(frame.images, frame.plates, cameras, used)
            break
        except ReconstructionError as exc:
            result = exc
            if exc.reason is not FailureReason.HULL_COLLAPSED:
                break
    return result, used, time.process_time() - start


@dataclass
class Tally:
    """What one method scored over the frames."""

    worst: list[float] = field(default_factory=list)
    missing: list[float] = field(default_factory=list)
    extra: list[float] = field(default_factory=list)
    distances: list[float] = field(default_factory=list)
    cpu: list[float] = field(default_factory=list)
    failures: int = 0
    redone: int = 0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--cases", type=int, nargs="*", default=None, help="SWEEP indices")
    parser.add_argument("--frames", type=int, default=1)
    parser.add_argument("--scale", type=float, default=0.5)
    parser.add_argument("--compare", nargs="+", default=list(METHODS), choices=METHODS)
    args = parser.parse_args()
    rig = load_rig(REPO / "rig_config" / "sim-50.yaml", render_scale=args.scale)
    cameras = camera_calibs(rig)
    reference = ReconstructionParams(volume=volume_box(rig), refine=None)
    methods = {name: method_params(name, reference) for name in args.compare}
    cases = [SWEEP[i] for i in (args.cases if args.cases is not None else range(len(SWEEP)))]
    print(
        f"sim-50 at scale {args.scale}, {args.frames} frame(s) per case; per method: "
        "silhouette error % of person pixels (median / worst view, the median view's "
        "missing - and extra + pixels), surface distance cm (or the failure), CPU s for "
        "the frame's reconstruction, R = the fast path redid its windows"
    )
    width = 50
    print(f"{'case':<34}" + "".join(f" | {name:^{width}}" for name in methods))
    tallies = {name: Tally() for name in methods}
    for case in cases:
        start = time.perf_counter()
        frames = render_case(case, rig, TIMES_S[: args.frames])
        if case is cases[0]:
            # untimed: the first fast frame builds what is kept across frames (the grids'
            # projections, the plates' coarse levels), as a worker's first frame does
            reconstruct_timed(frames[0], cameras, method_params("fast-before", reference))
        for k, frame in enumerate(frames):
            row = f"{case.label + f'@{k}':<34}"
            for name, params in methods.items():
                tally = tallies[name]
                result, used, cpu = reconstruct_timed(frame, cameras, params)
                masks, redone = used_silhouettes(frame, cameras, used)
                wrong, missing = silhouette_errors(masks, frame.masks)
                extra = float(np.median(wrong - missing))
                tally.worst.append(float(wrong.max()))
                tally.missing.append(float(np.median(missing)))
                tally.extra.append(extra)
                tally.cpu.append(cpu)
                tally.redone += int(redone)
                row += (
                    f" | {100 * np.median(wrong):5.2f} / {100 * wrong.max():5.2f}"
                    f" ({100 * np.median(missing):5.2f} - {100 * extra:5.2f} +)"
                )
                if isinstance(result, ReconstructionError):
                    tally.failures += 1
                    row += f" {result.reason.value[:6]:>6}"
                else:
                    d = surface_distance(
                        result.vertices,
                        result.faces,
                        frame.vertices,
                        frame.faces,
                        rng=np.random.default_rng(0),
                    ).symmetric
                    tally.distances.append(d)
                    row += f" {100 * d:6.2f}"
                row += f" {cpu:5.1f}s{' R' if redone else '  '}"
            print(row + f"   ({time.perf_counter() - start:.0f} s)", flush=True)
    base_cpu = np.mean(tallies["fast-before"].cpu) if "fast-before" in tallies else float("nan")
    for name, tally in tallies.items():
        n = len(tally.worst)
        d = np.array(tally.distances)
        print(
            f"{name}: reconstructed {len(d)} of {n} ({tally.failures} failed); every view "
            f"<= 1 %: {sum(w <= 0.01 for w in tally.worst)}; median view missing / extra, "
            f"mean over frames: {100 * np.mean(tally.missing):.2f} / "
            f"{100 * np.mean(tally.extra):.2f} %; surface mean "
            f"{100 * d.mean() if len(d) else float('nan'):.2f} cm, <= 0.6 cm: "
            f"{int((d <= 0.006).sum())}; CPU {np.mean(tally.cpu):.1f} s a frame "
            f"(x{np.mean(tally.cpu) / base_cpu:.2f} fast-before); redone {tally.redone}"
        )


if __name__ == "__main__":
    main()
