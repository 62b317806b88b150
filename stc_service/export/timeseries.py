"""A time-series figure of a take: per-joint x, y, z, speed and confidence over time.

One row per quantity, time (s) = frame index / fps along the bottom, one coloured line per
chosen joint (named in the legend). A reference (e.g. the ground truth) is drawn dashed in the
same colour, matched by frame index. Frames the method flagged or rejected (the sequence's
``problems``) are marked with a red band on every row. Missing samples leave gaps.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from stc_service.export.plot import _pyplot, match_reference
from stc_service.skeleton.joints import JOINT_NAMES, Joint
from stc_service.skeleton.sequence import SkeletonSequence

if TYPE_CHECKING:
    from matplotlib.figure import Figure

DEFAULT_JOINTS: tuple[int, ...] = (
    Joint.HEAD,
    Joint.HAND_LEFT,
    Joint.HAND_RIGHT,
    Joint.FOOT_LEFT,
    Joint.FOOT_RIGHT,
)
ROWS = ("x (m)", "y (m)", "z (m)", "speed (m/s)", "confidence")
FLAG_COLOUR = "tab:red"


def joint_speeds(sequence: SkeletonSequence) -> np.ndarray:
    """speeds : (T, 20) float m/s, |central difference| over the frames' times (one-sided at
    the ends and next to gaps in the frame indices); NaN where a neighbour is missing."""
    t = sequence.frame_indices.astype(float) / sequence.fps
    if sequence.n_frames < 2:
        return np.full((sequence.n_frames, sequence.joints.shape[1]), np.nan)
    velocity = np.gradient(sequence.joints, t, axis=0)
    return np.linalg.norm(velocity, axis=2)


def parse_joint_names(text: str) -> tuple[int, ...]:
    """'hand_left,foot_right' -> joint indices; ValueError naming an unknown joint."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in JOINT_NAMES]
    if unknown or not names:
        raise ValueError(
            f"unknown joint {unknown[0]!r}" if unknown else "no joint named",
        )
    return tuple(JOINT_NAMES.index(n) for n in names)


def timeseries_figure(
    sequence: SkeletonSequence,
    joints: Sequence[int] = DEFAULT_JOINTS,
    reference: SkeletonSequence | None = None,
    title: str | None = None,
) -> Figure:
    """The figure (see the module docstring); joints : joint-table indices to draw."""
    if sequence.n_frames == 0:
        raise ValueError("the sequence has no frames to plot")
    plt = _pyplot()
    t = sequence.frame_indices / sequence.fps
    speeds = joint_speeds(sequence)
    values = [sequence.joints[..., 0], sequence.joints[..., 1], sequence.joints[..., 2]]
    values += [speeds, sequence.confidence]
    matched = match_reference(sequence, reference) if reference is not None else None
    reference_values: list[np.ndarray] = []
    if reference is not None and matched is not None:
        ref = np.where((matched >= 0)[:, None, None], reference.joints[matched], np.nan)
        ref_speeds = joint_speeds(reference)[matched]
        ref_speeds[matched < 0] = np.nan
        reference_values = [ref[..., 0], ref[..., 1], ref[..., 2], ref_speeds]

    fig, axes = plt.subplots(len(ROWS), 1, sharex=True, figsize=(9.0, 1.9 * len(ROWS) + 0.6))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    flagged = sorted({index for index, _ in sequence.problems})
    for ax, label, data, row in zip(axes, ROWS, values, range(len(ROWS)), strict=True):
        for k, joint in enumerate(joints):
            colour = colours[k % len(colours)]
            ax.plot(t, data[:, joint], color=colour, lw=1.2, label=JOINT_NAMES[joint])
            if row < len(reference_values):
                ax.plot(t, reference_values[row][:, joint], color=colour, lw=0.9, ls="--")
        for index in flagged:
            ax.axvspan(
                (index - 0.5) / sequence.fps,
                (index + 0.5) / sequence.fps,
                color=FLAG_COLOUR,
                alpha=0.25,
                lw=0,
            )
        ax.set_ylabel(label, fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(True, lw=0.3)
    axes[-1].set_ylim(-0.05, 1.05)
    axes[-1].set_xlabel("time (s)", fontsize=8)
    handles, labels = axes[0].get_legend_handles_labels()
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    if reference is not None:
        handles.append(Line2D([], [], color="0.3", ls="--", lw=0.9))
        labels.append(f"reference ({reference.stage}), dashed")
    if flagged:
        handles.append(Patch(color=FLAG_COLOUR, alpha=0.25))
        labels.append(f"flagged frames ({len(flagged)})")
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 4), fontsize=7)
    fig.suptitle(
        title or f"skeleton ({sequence.stage}) over time, {sequence.fps:g} fps", fontsize=10
    )
    fig.tight_layout(rect=(0.0, 0.05, 1.0, 1.0))
    return fig
