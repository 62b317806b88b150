"""Write the simulated rig config (default: the 50-camera rig in rig_config/sim-50.yaml).

    python scripts/make_sim_rig.py -o rig_config/sim-50.yaml

Deterministic: the same arguments always write the same file, so the committed YAML can be
checked against a fresh run (tests/test_rig_config.py does).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:  # runnable from a clone without `pip install -e .`
    sys.path.insert(0, str(REPO_ROOT))

from drivers.config import dump_rig  # noqa: E402
from drivers.sim.layout import DEFAULT_SEED, coverage, sim_rig, volume_outline  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("-o", "--output", type=Path, required=True, help="rig YAML to write")
    parser.add_argument("-n", "--cameras", type=int, default=50, help="number of cameras")
    parser.add_argument("--seed", type=int, default=DEFAULT_SEED, help="calibration seed")
    parser.add_argument("--fps", type=float, default=30.0, help="software trigger rate")
    args = parser.parse_args(argv)

    rig = sim_rig(args.cameras, fps=args.fps, rng=args.seed)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    dump_rig(rig, args.output)
    seen = coverage(rig, volume_outline(rig.volume))
    print(
        f"wrote {args.output}: {len(rig.cameras)} cameras; "
        f"cameras seeing the volume's outline: min {seen.min()}, max {seen.max()}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
