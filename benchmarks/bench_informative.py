"""The colour-informed carving's cost per frame (``reconstruction/informative.py``).

For each case of ``drivers.sim.appearance_sweep.SWEEP`` named with ``--cases``, renders
the 50-camera rig (``rig_config/sim-50.yaml``) at ``--scale`` for ``--frames`` poses of one
take, makes the silhouettes the step starts from (the defaults without it), then times the
step as the pipeline runs it on every frame of the take: the cameras' gains and the rule.

* **now**: the gains from ``TAKE_GAINS`` (once per take), the band estimate before any
  voxel work, the rule only where the estimate says it may add something.
* **same rule**: as now, but with the fifth round's rule (no weak vetoes, no test of the
  colours of the views that see a survivor first: ``visible_match_fraction`` 0), whose
  silhouettes must equal the base's where the base is the fifth round's code.
* **base**: the same step in another checkout (``--baseline-tree``: its
  ``stc_service/reconstruction/informative.py``, loaded beside this tree's other modules),
  or without one: this tree with the gains computed per frame and no band estimate.

The three are interleaved frame by frame (the best of ``--repeats`` each); it prints, per
case, seconds per frame for each, the ratios base / same rule and base / now, and in how
many views the same rule's silhouettes differ from the base's.

    python benchmarks/bench_informative.py [--cases 0 1 6 10 13] [--scale 0.125]
        [--frames 3] [--baseline-tree /path/to/a/checkout]
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import numpy as np

from drivers.config import load_rig
from drivers.sim.appearance_sweep import SWEEP, render_case
from stc_service.jobs.capture_io import camera_calibs, volume_box
from stc_service.reconstruction import informative
from stc_service.reconstruction.pipeline import ReconstructionParams, silhouettes_of
from stc_service.reconstruction.silhouette import noise_scale

REPO = Path(__file__).resolve().parent.parent
Step = Callable[..., dict[str, np.ndarray]]


def load_baseline(tree: Path) -> ModuleType:
    """The other checkout's informative.py as a module of its own."""
    path = tree / "stc_service" / "reconstruction" / "informative.py"
    if not path.is_file():
        raise SystemExit(f"{tree}: no stc_service/reconstruction/informative.py there")
    spec = importlib.util.spec_from_file_location("baseline_informative", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its pydantic dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def step_of(module: ModuleType, memo: bool, params: object) -> Step:
    """The step as ``pipeline._add_informative`` runs it, with ``module``'s functions."""
    take_gains = informative.TakeGains() if memo else None

    def step(images, plates, masks, cameras, volume, scales):  # type: ignore[no-untyped-def]
        if take_gains is not None:
            gains = take_gains(plates, cameras, volume)
        else:
            gains = module.camera_gains(plates, cameras, volume)
        result = module.informative_silhouettes(
            images, masks, cameras, volume, gains, scales, params
        )
        return dict(result.masks)

    return step


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--cases", type=int, nargs="*", default=[0, 1, 6, 10, 13])
    parser.add_argument("--scale", type=float, default=0.125)
    parser.add_argument("--frames", type=int, default=3)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--baseline-tree", type=Path, default=None)
    args = parser.parse_args()
    rig = load_rig(REPO / "rig_config" / "sim-50.yaml", render_scale=args.scale)
    cameras = camera_calibs(rig)
    volume = volume_box(rig)
    # the first reconstruction attempt's silhouettes (no cross-view fill), less the step
    before = ReconstructionParams(volume=volume, refine=None, fill=None, informative=None)
    if args.baseline_tree is not None:
        old = load_baseline(args.baseline_tree)
        base = step_of(old, memo=False, params=old.InformativeParams())
        base_name = str(args.baseline_tree)
    else:
        params = informative.InformativeParams(min_median_band=0.0)
        base = step_of(informative, memo=False, params=params)
        base_name = "this tree, gains per frame, no band estimate"
    print(
        f"sim-50 at scale {args.scale}, {args.frames} frames per case, best of "
        f"{args.repeats}; base = {base_name}; seconds per frame (gains + rule)"
    )
    names = ("base", "same rule", "now")
    totals = dict.fromkeys(names, 0.0)
    for index in args.cases:
        case = SWEEP[index]
        frames = render_case(case, rig, [1.0 + 0.2 * k for k in range(args.frames)])
        plates = frames[0].plates  # one take: the same plate arrays for every frame
        steps = {
            "base": base,
            "same rule": step_of(
                informative, True, informative.InformativeParams(visible_match_fraction=0.0)
            ),
            "now": step_of(informative, memo=True, params=informative.InformativeParams()),
        }
        inputs = []
        for frame in frames:
            masks, _ = silhouettes_of(frame.images, plates, cameras, before, {})
            scales = {c.id: noise_scale(frame.images[c.id], plates[c.id]) for c in cameras}
            inputs.append((frame.images, plates, masks, cameras, volume, scales))
        seconds = dict.fromkeys(names, 0.0)
        differ = 0
        for frame_inputs in inputs:
            best = dict.fromkeys(names, np.inf)
            outs = {}
            for _ in range(args.repeats):
                for name, step in steps.items():
                    start = time.perf_counter()
                    outs[name] = step(*frame_inputs)
                    best[name] = min(best[name], time.perf_counter() - start)
            base_out, same_out = outs["base"], outs["same rule"]
            differ += sum(not np.array_equal(base_out[c], same_out[c]) for c in base_out)
            for name in names:
                seconds[name] += best[name] / len(inputs)
        for name in names:
            totals[name] += seconds[name] / len(args.cases)
        print(
            f"{case.label:<34} base {seconds['base']:6.3f} s  same rule "
            f"{seconds['same rule']:6.3f} s (x{seconds['base'] / seconds['same rule']:5.1f})  "
            f"now {seconds['now']:6.3f} s (x{seconds['base'] / seconds['now']:5.1f})  "
            f"views differing, base vs same rule: {differ} of {len(inputs) * len(cameras)}",
            flush=True,
        )
    print(
        "mean over cases, s per frame: "
        + ", ".join(f"{name} {totals[name]:.3f}" for name in names)
        + f" (base / same rule x{totals['base'] / totals['same rule']:.2f}, "
        f"base / now x{totals['base'] / totals['now']:.2f})"
    )


if __name__ == "__main__":
    main()
