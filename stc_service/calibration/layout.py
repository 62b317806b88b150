"""``stc rig show``: a rig's cameras as text, and its layout drawn to a PNG."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from drivers.config import CameraConfig, RigConfig
from stc_service.calibration.layout_labels import place_labels

if TYPE_CHECKING:
    from matplotlib.figure import Figure
    from matplotlib.transforms import Bbox


def _view(cam: CameraConfig) -> tuple[float, float]:
    """Azimuth and elevation (degrees) of the optical axis in the world."""
    axis = cam.R_array[2]
    return math.degrees(math.atan2(axis[1], axis[0])), math.degrees(math.asin(axis[2]))


def _fov_deg(cam: CameraConfig) -> tuple[float, float]:
    K = cam.K_array
    return (
        math.degrees(2 * math.atan(cam.width / (2 * K[0, 0]))),
        math.degrees(2 * math.atan(cam.height / (2 * K[1, 1]))),
    )


def rig_summary(rig: RigConfig) -> list[str]:
    """One line for the rig, one per camera (centre, view direction, lens)."""
    centres = np.array([c.center for c in rig.cameras])
    radius = np.hypot(centres[:, 0], centres[:, 1])
    lines = [
        f"rig {rig.name}: {len(rig.cameras)} cameras, trigger {rig.trigger.source} "
        f"{rig.trigger.fps:g} fps, volume {list(rig.volume.min)} .. {list(rig.volume.max)} m",
        f"  camera heights {centres[:, 2].min():.2f} .. {centres[:, 2].max():.2f} m, "
        f"distance from the z axis {radius.min():.2f} .. {radius.max():.2f} m",
        f"  {'camera':<10} {'backend':<8} {'size':>10} {'fx px':>8} {'fov deg':>11} "
        f"{'centre x y z (m)':>22} {'azim':>6} {'elev':>6} {'k1':>7}",
    ]
    for cam in rig.cameras:
        azimuth, elevation = _view(cam)
        fov_x, fov_y = _fov_deg(cam)
        c = cam.center
        lines.append(
            f"  {cam.id:<10} {cam.backend:<8} {f'{cam.width}x{cam.height}':>10} "
            f"{cam.K_array[0, 0]:>8.1f} {f'{fov_x:.0f}x{fov_y:.0f}':>11} "
            f"{c[0]:>7.3f}{c[1]:>7.3f}{c[2]:>7.3f}  {azimuth:>6.1f} {elevation:>6.1f} "
            f"{cam.dist_array[0]:>7.3f}"
        )
    return lines


def draw_layout(rig: RigConfig, path: Path, dpi: int = 120) -> Figure:
    """Top view and side view of the camera centres (coloured by height, with its colour
    scale), their view directions, the capture volume and the world axes, to a PNG; camera
    labels never overlap (``layout_labels.place_labels``). Returns the figure drawn."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import figure as mpl_figure
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.patches import Rectangle

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = mpl_figure.Figure(figsize=(14, 6.5), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    top, side = fig.subplots(1, 2)
    centres = np.array([c.center for c in rig.cameras]).reshape(-1, 3)
    axes = np.array([c.R_array[2] for c in rig.cameras]).reshape(-1, 3)
    lo, hi = np.array(rig.volume.min), np.array(rig.volume.max)
    heights = centres[:, 2] if len(centres) else np.zeros(1)
    arrow = 0.6
    views = ((top, (0, 1), ("x (m)", "y (m)")), (side, (0, 2), ("x (m)", "z (m)")))
    dots = None
    for ax, (i, j), labels in views:
        ax.add_patch(
            Rectangle(
                (lo[i], lo[j]), hi[i] - lo[i], hi[j] - lo[j], fill=False, ls="--", color="0.5"
            )
        )
        ax.quiver(
            centres[:, i],
            centres[:, j],
            axes[:, i] * arrow,
            axes[:, j] * arrow,
            angles="xy",
            scale_units="xy",
            scale=1,
            width=0.003,
            color="tab:blue",
        )
        dots = ax.scatter(
            centres[:, i],
            centres[:, j],
            s=14,
            c=centres[:, 2],
            cmap="viridis",
            vmin=float(heights.min()),
            vmax=float(heights.max()),
            zorder=3,
        )
        ax.annotate("", xy=(0.5, 0), xytext=(0, 0), arrowprops={"color": "red", "width": 1})
        ax.annotate(
            "",
            xy=(0, 0.5),
            xytext=(0, 0),
            arrowprops={"color": "green" if j == 1 else "blue", "width": 1},
        )
        ax.set_xlabel(labels[0])
        ax.set_ylabel(labels[1])
        ax.set_aspect("equal")
        ax.margins(0.18)  # room for the labels pushed outward
        ax.grid(alpha=0.3)
    if rig.cameras:
        side.axhline(0.0, color="0.3", lw=1)
    side.set_title("side view (world +z up, floor z = 0)")
    top.set_title(f"{rig.name}: top view ({len(rig.cameras)} cameras)")
    assert dots is not None
    fig.colorbar(dots, ax=[top, side], label="camera height z (m)", shrink=0.8, pad=0.02)
    # the labels are placed in display coordinates: fix the layout, the limits and the
    # aspect first (one draw), then nothing may move them
    canvas.draw()
    for ax, _, _ in views:
        ax.set_xlim(ax.get_xlim())
        ax.set_ylim(ax.get_ylim())
    renderer = canvas.get_renderer()
    ids = [cam.id for cam in rig.cameras]
    taken: list[Bbox] = []
    counts = []
    for ax, (i, j), _ in views:
        middle = np.array([(lo[i] + hi[i]) / 2, (lo[j] + hi[j]) / 2])
        if j == 2:
            middle[1] = float(np.median(heights))
        placed = place_labels(ax, centres[:, [i, j]], ids, middle, renderer, taken=taken)
        counts.append(len(placed))
    top.set_title(
        f"{rig.name}: top view ({len(rig.cameras)} cameras, {counts[0]} labelled "
        "where they do not overlap)"
    )
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=dpi)
    tmp.replace(path)
    return fig
