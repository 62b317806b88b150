"""Camera labels of the rig layout plot that do not overlap: each label is pushed outward
from the rig's centre, in repel steps, until it clears the labels already placed; a camera
whose label finds no free place within the steps stays unlabelled (its dot is still drawn)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.backend_bases import RendererBase
    from matplotlib.text import Annotation
    from matplotlib.transforms import Bbox

REPEL_STEPS_PT = (3.0, 9.0, 15.0, 21.0, 27.0)
"""Offsets (points) tried in turn along the outward direction."""
GAP_PX = 1.0
"""Labels closer than this (display pixels) count as touching."""


def place_labels(
    ax: Axes,
    points: np.ndarray,
    labels: Sequence[str],
    centre: np.ndarray,
    renderer: RendererBase,
    fontsize: float = 6.0,
    taken: list[Bbox] | None = None,
) -> list[Annotation]:
    """Annotate ``points`` (N, 2) data coordinates with ``labels`` without overlaps.

    The axes' limits and position must be final (draw the figure once first): the check is
    made in display coordinates. ``taken`` : boxes (display) already occupied; the placed
    labels' boxes are appended to it. Returns the annotations placed (<= N).
    """
    taken = [] if taken is None else taken
    placed: list[Annotation] = []
    inside = ax.get_window_extent(renderer)
    display = ax.transData.transform(np.asarray(points, dtype=float))
    middle = ax.transData.transform(np.asarray(centre, dtype=float).reshape(1, 2))[0]
    for label, at, xy in zip(labels, display, np.asarray(points, dtype=float), strict=True):
        outward = at - middle
        norm = float(np.hypot(*outward))
        direction = outward / norm if norm > 1e-9 else np.array([0.7071, 0.7071])
        for step in REPEL_STEPS_PT:
            text = ax.annotate(
                label,
                (float(xy[0]), float(xy[1])),
                xytext=(float(direction[0] * step), float(direction[1] * step)),
                textcoords="offset points",
                fontsize=fontsize,
                ha="left" if direction[0] >= 0 else "right",
                va="bottom" if direction[1] >= 0 else "top",
            )
            box = text.get_window_extent(renderer).expanded(1.0, 1.0).padded(GAP_PX)
            fits = inside.contains(box.x0, box.y0) and inside.contains(box.x1, box.y1)
            if fits and not any(box.overlaps(other) for other in taken):
                taken.append(box)
                placed.append(text)
                break
            text.remove()
    return placed
