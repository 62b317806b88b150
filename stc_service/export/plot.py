"""A figure of a skeleton sequence: selected frames in 3D, from the front and the side."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from stc_service.skeleton.joints import BONES, LEFT_ARM, LEFT_LEG, RIGHT_ARM, RIGHT_LEG
from stc_service.skeleton.sequence import SkeletonSequence

_LEFT = {int(j) for j in LEFT_ARM + LEFT_LEG}
_RIGHT = {int(j) for j in RIGHT_ARM + RIGHT_LEG}
VIEWS = (("front", 10.0, 90.0), ("side", 10.0, 0.0))  # the actor faces +y


def pick_frames(n_frames: int, count: int) -> list[int]:
    """``count`` evenly spaced frame positions, first and last included."""
    if n_frames <= 0:
        return []
    return sorted({int(round(x)) for x in np.linspace(0, n_frames - 1, min(count, n_frames))})


def _bone_colour(child: int) -> str:
    if child in _LEFT:
        return "tab:blue"
    if child in _RIGHT:
        return "tab:red"
    return "0.2"


def plot_sequence(
    sequence: SkeletonSequence,
    out: Path,
    frames: Sequence[int] | None = None,
    reference: SkeletonSequence | None = None,
    title: str | None = None,
) -> Path:
    """Draw frames (positions in the sequence) as rows, two 3-D views each; left limbs blue.

    ``reference`` (e.g. the ground truth) is drawn in grey behind the skeleton.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    frames = list(frames) if frames is not None else pick_frames(sequence.n_frames, 4)
    if not frames:
        raise ValueError("the sequence has no frames to plot")
    joints = sequence.joints
    finite = joints[np.isfinite(joints).all(axis=2)]
    if finite.size == 0:
        raise ValueError("the sequence has no joint positions to plot")
    lo, hi = finite.min(axis=0), finite.max(axis=0)
    centre, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 0.5)

    fig = plt.figure(figsize=(3.2 * len(VIEWS), 3.2 * len(frames)))
    for row, f in enumerate(frames):
        for col, (name, elev, azim) in enumerate(VIEWS):
            ax = fig.add_subplot(
                len(frames), len(VIEWS), row * len(VIEWS) + col + 1, projection="3d"
            )
            if reference is not None and f < reference.n_frames:
                _draw(ax, reference.joints[f], grey=True)
            _draw(ax, joints[f], grey=False)
            ax.set_xlim(centre[0] - half, centre[0] + half)
            ax.set_ylim(centre[1] - half, centre[1] + half)
            ax.set_zlim(max(0.0, centre[2] - half), centre[2] + half)
            ax.set_box_aspect((1, 1, 1))
            ax.view_init(elev=elev, azim=azim)
            ax.set_title(f"frame {int(sequence.frame_indices[f])} ({name})", fontsize=8)
            ax.tick_params(labelsize=5)
    fig.suptitle(title or f"skeleton ({sequence.stage}), {sequence.fps:g} fps", fontsize=10)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _draw(ax: Any, pts: np.ndarray, grey: bool) -> None:
    for parent, child in BONES:
        a, b = pts[parent], pts[child]
        if np.isfinite(a).all() and np.isfinite(b).all():
            colour = "0.75" if grey else _bone_colour(child)
            ax.plot(*zip(a, b, strict=True), color=colour, lw=1.0 if grey else 1.8)
    ok = np.isfinite(pts).all(axis=1)
    if not grey:
        ax.scatter(*pts[ok].T, s=6, color="k", depthshade=False)
