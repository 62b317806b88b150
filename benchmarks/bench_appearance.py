"""Silhouettes and meshes over the appearance sweep (studios x clothing x bodies).

For every case of ``drivers.sim.appearance_sweep.SWEEP`` (or those named with ``--cases``):
renders the 50-camera rig (``rig_config/sim-50.yaml``) at ``--scale`` for ``--frames``
poses, then prints, for the silhouettes of the current method and of the baseline (the
colour model alone: any darker pixel of the plate's hue is a shadow, fixed thresholds, no
cross-view filling, no hull check), the silhouette error per view (|wrong pixels| /
|true person pixels|, median and worst view, and the missing part), and with ``--mesh``
the reconstruction's surface distance to the true mesh (or the failure reason). The last
lines give how many cases
meet the issue's targets (<= 1 % per view, <= 0.6 cm).

    python benchmarks/bench_appearance.py [--cases 0 1 2] [--frames 1] [--mesh]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from drivers.config import load_rig
from drivers.sim.appearance_sweep import SWEEP, render_case
from stc_service.jobs.capture_io import camera_calibs, volume_box
from stc_service.reconstruction.errors import FailureReason, ReconstructionError
from stc_service.reconstruction.metrics import surface_distance
from stc_service.reconstruction.pipeline import (
    ReconstructionParams,
    reconstruct_frame,
    silhouettes_of,
)

REPO = Path(__file__).resolve().parent.parent
TIMES_S = (1.0, 2.2, 0.4)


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


def product_silhouettes(frame, cameras, params):  # type: ignore[no-untyped-def]
    """The silhouettes ``reconstruct_frame`` meshes with ``params``: with
    ``fill_only_on_collapse``, the unfilled ones unless their hull collapses."""
    if params.fill is not None and params.fill_only_on_collapse:
        unfilled = replace(params, fill=None)
        try:
            reconstruct_frame(frame.images, frame.plates, cameras, unfilled)
            params = unfilled
        except ReconstructionError as exc:
            if exc.reason is not FailureReason.HULL_COLLAPSED:
                params = unfilled
    masks, _ = silhouettes_of(frame.images, frame.plates, cameras, params, {})
    return masks


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--cases", type=int, nargs="*", default=None, help="SWEEP indices")
    parser.add_argument("--frames", type=int, default=1)
    parser.add_argument("--scale", type=float, default=0.25)
    parser.add_argument("--mesh", action="store_true", help="also reconstruct the meshes")
    parser.add_argument(
        "--no-fill", action="store_true", help="current code without the cross-view filling"
    )
    args = parser.parse_args()
    rig = load_rig(REPO / "rig_config" / "sim-50.yaml", render_scale=args.scale)
    cameras = camera_calibs(rig)
    current = ReconstructionParams(volume=volume_box(rig), refine=None)
    if args.no_fill:
        current = replace(current, fill=None)
    baseline = replace(current, floor_shadow=None, adapt_noise=False, consistency=None, fill=None)
    cases = [SWEEP[i] for i in (args.cases if args.cases is not None else range(len(SWEEP)))]
    print(
        f"sim-50 at scale {args.scale}, {args.frames} frame(s) per case; silhouette error "
        "% of person pixels (median / worst view, missing median); surface distance cm"
    )
    print(
        f"{'case':<34} {'baseline err':>17} {'miss':>6}   {'current err':>17} {'miss':>6}"
        + ("   base cm   curr cm" if args.mesh else "")
    )
    worst_views: list[float] = []
    distances: list[float] = []
    failures = 0
    for case in cases:
        start = time.perf_counter()
        frames = render_case(case, rig, TIMES_S[: args.frames])
        for k, frame in enumerate(frames):
            row = f"{case.label + f'@{k}':<34}"
            for params in (baseline, current):
                masks = product_silhouettes(frame, cameras, params)
                wrong, missing = silhouette_errors(masks, frame.masks)
                row += (
                    f" {100 * np.median(wrong):7.2f} / {100 * wrong.max():7.2f}"
                    f" {100 * np.median(missing):6.2f}  "
                )
                if params is current:
                    worst_views.append(float(wrong.max()))
            if args.mesh:
                for params in (baseline, current):
                    try:
                        result = reconstruct_frame(frame.images, frame.plates, cameras, params)
                        d = surface_distance(
                            result.vertices,
                            result.faces,
                            frame.vertices,
                            frame.faces,
                            rng=np.random.default_rng(0),
                        ).symmetric
                        row += f" {100 * d:9.2f}"
                        if params is current:
                            distances.append(d)
                    except ReconstructionError as exc:
                        row += f" {exc.reason.value:>9}"
                        if params is current:
                            failures += 1
            print(row + f"   ({time.perf_counter() - start:.0f} s)", flush=True)
    n = len(worst_views)
    ok = sum(w <= 0.01 for w in worst_views)
    print(f"frames with every view's silhouette error <= 1 %: {ok} of {n}")
    if args.mesh:
        good = sum(d <= 0.006 for d in distances)
        print(
            f"frames reconstructed: {len(distances)} of {n} ({failures} failed); "
            f"surface distance <= 0.6 cm: {good}; mean "
            f"{100 * np.mean(distances) if distances else float('nan'):.2f} cm"
        )


if __name__ == "__main__":
    main()
