"""The colour-informed carving's cost per frame (``reconstruction/informative.py``).

For each case of ``drivers.sim.appearance_sweep.SWEEP`` named with ``--cases``, renders
the 50-camera rig (``rig_config/sim-50.yaml``) at ``--scale`` for ``--frames`` poses of one
take, makes the silhouettes the step starts from (the defaults without it), then times the
step as the pipeline runs it on every frame of the take: the cameras' gains and the rule.

* **now**: the gains from ``TAKE_GAINS`` (once per take), the band estimate before any
  voxel work, the rule only where the estimate says it may add something.
* **base**: the same step in another checkout (``--baseline-tree``: its
  ``stc_service/reconstruction/informative.py``, loaded beside this tree's other modules),
  or without one: this tree with the gains computed per frame and no band estimate.

The two are interleaved frame by frame (the best of ``--repeats`` each); it prints, per
case, seconds per frame for each, their ratio, and whether the silhouettes are the same
to the pixel.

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
    before = ReconstructionParams(volume=volume, refine=None, informative=None)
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
    totals = {"base": 0.0, "now": 0.0}
    for index in args.cases:
        case = SWEEP[index]
        frames = render_case(case, rig, [1.0 + 0.2 * k for k in range(args.frames)])
        plates = frames[0].plates  # one take: the same plate arrays for every frame
        now = step_of(informative, memo=True, params=informative.InformativeParams())
        inputs = []
        for frame in frames:
            masks, _ = silhouettes_of(frame.images, plates, cameras, before, {})
            scales = {c.id: noise_scale(frame.images[c.id], plates[c.id]) for c in cameras}
            inputs.append((frame.images, plates, masks, cameras, volume, scales))
        seconds = {"base": 0.0, "now": 0.0}
        same = True
        for frame_inputs in inputs:
            best = {"base": np.inf, "now": np.inf}
            outs = {}
            for _ in range(args.repeats):
                for name, step in (("base", base), ("now", now)):
                    start = time.perf_counter()
                    outs[name] = step(*frame_inputs)
                    best[name] = min(best[name], time.perf_counter() - start)
            same &= all(np.array_equal(outs["base"][c], outs["now"][c]) for c in outs["base"])
            for name in seconds:
                seconds[name] += best[name] / len(inputs)
        for name in totals:
            totals[name] += seconds[name] / len(args.cases)
        print(
            f"{case.label:<34} base {seconds['base']:6.3f} s  now {seconds['now']:6.3f} s  "
            f"x{seconds['base'] / max(seconds['now'], 1e-9):6.1f}  "
            f"silhouettes {'identical' if same else 'DIFFER'}",
            flush=True,
        )
    print(
        f"mean over cases: base {totals['base']:.3f} s, now {totals['now']:.3f} s per frame "
        f"(x{totals['base'] / max(totals['now'], 1e-9):.2f})"
    )


if __name__ == "__main__":
    main()
