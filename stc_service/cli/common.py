"""What every ``stc`` command shares: the user-error type, output, common arguments."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from stc_service.skeleton.sequence import SkeletonSequence

REPO_ROOT = Path(__file__).resolve().parents[2]


class UserError(Exception):
    """A problem with the user's input: reported as one line, exit status 2."""


def default_rig_path() -> Path:
    """``STC_RIG`` if set, else the simulated 50-camera rig of this checkout."""
    env = os.environ.get("STC_RIG")
    return Path(env) if env else REPO_ROOT / "rig_config" / "sim-50.yaml"


def given(**options: Any) -> dict[str, Any]:
    """The options the user gave (those not None), to pass on as keyword arguments."""
    return {name: value for name, value in options.items() if value is not None}


def out(text: str) -> None:
    sys.stdout.write(text + "\n")
    sys.stdout.flush()


def read_skeleton_arg(path: Path) -> SkeletonSequence:
    from stc_service.export.skeleton_json import read_skeleton
    from stc_service.skeleton.sequence import SkeletonFormatError

    try:
        return read_skeleton(path)
    except SkeletonFormatError as exc:
        raise UserError(str(exc)) from None


def print_calibration_summary(run: Callable[[], Any]) -> int:
    """Run a calibration command; its errors become one-line user errors."""
    from stc_service.calibration.errors import CalibrationError

    try:
        summary = run()
    except (CalibrationError, ValueError) as exc:
        raise UserError(str(exc)) from None
    for line in summary.lines():
        out(line)
    return 0
