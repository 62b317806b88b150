"""What a take records (how many frame sets, which action): the rules the CLI and the API
share."""

from __future__ import annotations

import importlib
import math

DEFAULT_SECONDS = 2.0
"""The take's length when neither seconds nor frames are given (``stc capture``)."""


def frames_for(fps: float, *, seconds: float | None = None, frames: int | None = None) -> int:
    """Frame sets of a take: ``frames`` as given, else enough to cover ``seconds`` at ``fps``
    (rounded up, so 1.01 s at 30 fps is 31 sets, and never fewer than one), else
    :data:`DEFAULT_SECONDS`.

    raises : ValueError for fps <= 0 or a take of no frame set
    """
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    if frames is not None:
        n = int(frames)
    else:
        length = DEFAULT_SECONDS if seconds is None else float(seconds)
        # a product that lands a hair above a whole number (0.1 * 30) is that number; any
        # positive length records at least one frame set
        n = max(1, math.ceil(length * fps - 1e-9)) if length > 0 else 0
    if n < 1:
        raise ValueError("the take must have at least one frame (seconds or frames)")
    return n


class UnknownActionError(ValueError):
    """A simulated rig was asked for a motion it does not know."""


def simulated_actions() -> tuple[str, ...] | None:
    """The sim backend's built-in motions, or None when the sim package does not list them."""
    try:
        actions = importlib.import_module("drivers.sim.actions")
    except ImportError:
        return None
    names = getattr(actions, "ACTIONS", None)
    return tuple(sorted(names)) if names is not None else None


def check_action(action: str, *, simulated: bool) -> None:
    """Raise :class:`UnknownActionError` when a simulated rig cannot perform ``action`` (on a
    real rig the action is only a label)."""
    if not simulated:
        return
    known = simulated_actions()
    if known is not None and action not in known:
        raise UnknownActionError(
            f"unknown action {action!r} for the simulated rig; choose one of {', '.join(known)}"
        )
