"""The appearance sweep (``bench_appearance.py``) with this round's methods beside its own.

Adds to ``--compare``: ``before`` (the defaults without this round's change: the
colour-informed step's hull refuses a hull on the volume's sides and the step then adds
nothing, ``ReconstructionParams.informative_hull`` None) so that before and after come out
of one run. Every other option and method is ``bench_appearance.py``'s.

    python benchmarks/bench_appearance_cases.py --mesh --scale 0.5 --compare before now \\
        --cases 0 2 5 11 9 7
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run as a script

from benchmarks import bench_appearance  # noqa: E402
from stc_service.reconstruction.pipeline import ReconstructionParams  # noqa: E402

_OWN = bench_appearance.method_params


def method_params(name: str, now: ReconstructionParams) -> ReconstructionParams:
    """``bench_appearance.method_params`` and this round's ``before``."""
    if name == "before":
        return replace(now, informative_hull=None)
    return _OWN(name, now)


if __name__ == "__main__":
    bench_appearance.METHODS = ("before", *bench_appearance.METHODS)
    bench_appearance.method_params = method_params
    bench_appearance.main()
