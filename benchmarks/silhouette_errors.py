"""What the wrong silhouette pixels are: on the outline's rim, or away from it.

For every case of the appearance sweep (or ``--cases``), one frame at ``--scale``: the
silhouettes ``reconstruct_frame`` meshed (``bench_appearance.reconstruct_with_silhouettes``)
against the true masks, each view's missing and extra pixels split into the outline moved
by a pixel or two (*rim*: within ``--rim`` px of the true outline, and a missing pixel
within as many of the silhouette: a boundary bias; a 1 px rim is ~5 % of the person's
pixels at 1/2) and the rest (blobs, lost parts), those again split into the feet (nearer
the true mesh's points below 0.15 m than to the others, whatever the camera's roll: the
shoes, shadows beside them, the floor under dark trousers) and elsewhere (wall patches,
whole parts). Percentages of the true person pixels, median over the views (and the
worst view's total); a second line per case gives each class's share of the sum over the
views.

    python benchmarks/silhouette_errors.py [--cases 0 9 13] [--scale 0.25] [--rim 2]
        [--compare now]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))  # run as a script: its sibling modules

from benchmarks.bench_appearance import (  # noqa: E402
    METHODS,
    method_params,
    reconstruct_with_silhouettes,
)
from benchmarks.silhouette_classes import CLASSES, classify, feet_region  # noqa: E402
from drivers.config import load_rig  # noqa: E402
from drivers.sim.appearance_sweep import SWEEP, render_case  # noqa: E402
from stc_service.jobs.capture_io import camera_calibs, volume_box  # noqa: E402
from stc_service.reconstruction.pipeline import ReconstructionParams  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--cases", type=int, nargs="*", default=None, help="SWEEP indices")
    parser.add_argument("--scale", type=float, default=0.25)
    parser.add_argument("--rim", type=float, default=2.0, help="rim width, px")
    parser.add_argument("--compare", nargs="+", default=["now"], choices=METHODS)
    args = parser.parse_args()
    rig = load_rig(REPO / "rig_config" / "sim-50.yaml", render_scale=args.scale)
    cameras = camera_calibs(rig)
    by_id = {cam.id: cam for cam in cameras}
    now = ReconstructionParams(volume=volume_box(rig), refine=None)
    methods = {name: method_params(name, now) for name in args.compare}
    cases = [SWEEP[i] for i in (args.cases if args.cases is not None else range(len(SWEEP)))]
    print(
        f"sim-50 at scale {args.scale}, one frame per case; wrong pixels % of the person's, "
        f"median view per class (rim = within {args.rim:g} px of the true outline and, "
        "missing, of the silhouette; feet = nearer the true mesh's points below 0.15 m; "
        "- missing, + extra), worst view's total"
    )
    header = " ".join(f"{c:>6}" for c in CLASSES)
    print(f"{'case':<30} {'method':<12} {header}  {'worst':>6}  views<=1%")
    for case in cases:
        start = time.perf_counter()
        frame = render_case(case, rig, (1.0,))[0]
        for name, params in methods.items():
            _, masks = reconstruct_with_silhouettes(frame, cameras, params)
            views = [
                classify(
                    masks.get(cam, np.zeros_like(true)),
                    true,
                    args.rim,
                    feet_region(by_id[cam], frame.vertices),
                )
                for cam, true in frame.masks.items()
            ]
            fractions = np.array([v.fractions for v in views])
            totals = fractions.sum(axis=1)
            median = np.median(fractions, axis=0)
            share = np.array([v.pixels for v in views]).sum(axis=0)
            share = share / max(int(share.sum()), 1)
            print(
                f"{case.label:<30} {name:<12} "
                + " ".join(f"{100 * m:6.2f}" for m in median)
                + f"  {100 * totals.max():6.2f}  {int((totals <= 0.01).sum()):2d}/{len(views)}"
                + f"   ({time.perf_counter() - start:.0f} s)"
            )
            print(
                f"{'':<30} {'share':<12} " + " ".join(f"{100 * s:5.0f}%" for s in share),
                flush=True,
            )


if __name__ == "__main__":
    main()
