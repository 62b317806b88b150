"""A figure of a skeleton sequence: selected frames in 3D, from the front and the side.

Left limbs blue, right limbs red, the midline dark grey; a reference (e.g. the ground truth)
is drawn dashed in grey behind it, matched by frame index (not by position in the list), and
a frame the reference does not have says so in its title. Axes are labelled in metres and a
legend names the colours.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from stc_service.skeleton.joints import BONES, LEFT_ARM, LEFT_LEG, RIGHT_ARM, RIGHT_LEG
from stc_service.skeleton.sequence import SkeletonSequence

if TYPE_CHECKING:
    from matplotlib.figure import Figure

_LEFT = {int(j) for j in LEFT_ARM + LEFT_LEG}
_RIGHT = {int(j) for j in RIGHT_ARM + RIGHT_LEG}
VIEWS = (("front", 10.0, 90.0), ("side", 10.0, 0.0))  # the actor faces +y
LEFT_COLOUR, RIGHT_COLOUR, MIDLINE_COLOUR, REFERENCE_COLOUR = "tab:blue", "tab:red", "0.2", "0.45"


def pick_frames(n_frames: int, count: int) -> list[int]:
    """``count`` evenly spaced frame positions, first and last included."""
    if n_frames <= 0:
        return []
    return sorted({int(round(x)) for x in np.linspace(0, n_frames - 1, min(count, n_frames))})


def match_reference(sequence: SkeletonSequence, reference: SkeletonSequence) -> np.ndarray:
    """positions : (T,) int, the reference row with each frame's index, -1 where it has none."""
    lookup = {int(index): row for row, index in enumerate(reference.frame_indices)}
    return np.array([lookup.get(int(i), -1) for i in sequence.frame_indices], dtype=np.int64)


def _bone_colour(child: int) -> str:
    if child in _LEFT:
        return LEFT_COLOUR
    if child in _RIGHT:
        return RIGHT_COLOUR
    return MIDLINE_COLOUR


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def skeleton_figure(
    sequence: SkeletonSequence,
    frames: Sequence[int] | None = None,
    reference: SkeletonSequence | None = None,
    title: str | None = None,
) -> Figure:
    """The figure: frames (positions in the sequence) as rows, two 3-D views each."""
    plt = _pyplot()
    from matplotlib.lines import Line2D

    frames = list(frames) if frames is not None else pick_frames(sequence.n_frames, 4)
    if not frames:
        raise ValueError("the sequence has no frames to plot")
    joints = sequence.joints
    finite = joints[np.isfinite(joints).all(axis=2)]
    if finite.size == 0:
        raise ValueError("the sequence has no joint positions to plot")
    lo, hi = finite.min(axis=0), finite.max(axis=0)
    centre, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 0.5)
    matched = match_reference(sequence, reference) if reference is not None else None

    fig = plt.figure(figsize=(3.4 * len(VIEWS), 3.4 * len(frames) + 0.6))
    for row, f in enumerate(frames):
        index = int(sequence.frame_indices[f])
        for col, (name, elev, azim) in enumerate(VIEWS):
            ax = fig.add_subplot(
                len(frames), len(VIEWS), row * len(VIEWS) + col + 1, projection="3d"
            )
            note = ""
            if reference is not None and matched is not None:
                if matched[f] >= 0:
                    _draw(ax, reference.joints[matched[f]], reference_style=True)
                else:
                    note = ", no reference"
            _draw(ax, joints[f], reference_style=False)
            ax.set_xlim(centre[0] - half, centre[0] + half)
            ax.set_ylim(centre[1] - half, centre[1] + half)
            ax.set_zlim(max(0.0, centre[2] - half), centre[2] + half)
            ax.set_box_aspect((1, 1, 1))
            ax.view_init(elev=elev, azim=azim)
            ax.set_xlabel("x (m)", fontsize=6, labelpad=-8)
            ax.set_ylabel("y (m)", fontsize=6, labelpad=-8)
            ax.set_zlabel("z (m)", fontsize=6, labelpad=-8)
            ax.set_title(f"frame {index} ({name}{note})", fontsize=8)
            ax.tick_params(labelsize=5, pad=-3)
    handles = [
        Line2D([], [], color=LEFT_COLOUR, lw=1.8, label="left limbs"),
        Line2D([], [], color=RIGHT_COLOUR, lw=1.8, label="right limbs"),
        Line2D([], [], color=MIDLINE_COLOUR, lw=1.8, label="midline"),
    ]
    if reference is not None:
        label = f"reference ({reference.stage})"
        handles.append(Line2D([], [], color=REFERENCE_COLOUR, lw=1.2, ls="--", label=label))
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=7)
    fig.suptitle(title or f"skeleton ({sequence.stage}), {sequence.fps:g} fps", fontsize=10)
    fig.tight_layout(rect=(0.0, 0.04, 1.0, 1.0))
    return fig


def save_figure(fig: Figure, out: Path, dpi: int = 110) -> Path:
    """Write the figure as a PNG and free it."""
    plt = _pyplot()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out


def plot_sequence(
    sequence: SkeletonSequence,
    out: Path,
    frames: Sequence[int] | None = None,
    reference: SkeletonSequence | None = None,
    title: str | None = None,
) -> Path:
    """Draw ``skeleton_figure`` to the PNG ``out``."""
    return save_figure(skeleton_figure(sequence, frames, reference, title), out)


def _draw(ax: Any, pts: np.ndarray, reference_style: bool) -> None:
    for parent, child in BONES:
        a, b = pts[parent], pts[child]
        if np.isfinite(a).all() and np.isfinite(b).all():
            if reference_style:
                ax.plot(*zip(a, b, strict=True), color=REFERENCE_COLOUR, lw=1.2, ls="--")
            else:
                ax.plot(*zip(a, b, strict=True), color=_bone_colour(child), lw=1.8)
    ok = np.isfinite(pts).all(axis=1)
    if not reference_style:
        ax.scatter(*pts[ok].T, s=6, color="k", depthshade=False)
