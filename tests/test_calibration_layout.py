"""The rig layout plot (``stc rig show -o layout.png``) of the 50-camera rig: a colour scale
for the camera heights, and camera labels that do not overlap, checked on the figure the
function returns; the PNG read back."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
from matplotlib.colorbar import Colorbar
from matplotlib.figure import Figure
from matplotlib.text import Annotation
from PIL import Image

from drivers.config import RigConfig, load_rig
from stc_service.calibration.layout import draw_layout
from tests.rigs import SIM_50, small_sim_rig


def _colorbars(fig: Figure) -> list[Colorbar]:
    return [
        coll.colorbar
        for ax in fig.axes
        for coll in ax.collections
        if getattr(coll, "colorbar", None) is not None
    ]


def _camera_labels(fig: Figure, rig: RigConfig) -> list[tuple[int, Annotation]]:
    """(plot index 0 = top, 1 = side, annotation) of every camera label."""
    ids = {cam.id for cam in rig.cameras}
    return [
        (k, text)
        for k, ax in enumerate(fig.axes[:2])
        for text in ax.texts
        if isinstance(text, Annotation) and text.get_text() in ids
    ]


def test_the_50_camera_layout_has_a_height_scale_and_labels_that_do_not_overlap(
    tmp_path: Path,
) -> None:
    rig = load_rig(SIM_50)
    fig = draw_layout(rig, tmp_path / "layout.png", dpi=100)

    with Image.open(tmp_path / "layout.png") as png:
        assert png.size == (1400, 650)
        pixels = np.asarray(png.convert("RGB")).astype(int)
    assert (tmp_path / "layout.png").stat().st_size > 30_000
    assert (pixels.sum(axis=2) < 300).mean() > 0.005  # drawn, not blank

    # camera centres -R^T t, computed here from the YAML's R and t
    centres = {c.id: -np.array(c.R).T @ np.array(c.t) for c in rig.cameras}
    heights = np.array([c[2] for c in centres.values()])
    (colorbar,) = _colorbars(fig)
    assert colorbar.ax in fig.axes and colorbar.ax not in fig.axes[:2]
    assert colorbar.ax.get_ylabel() == "camera height z (m)"
    assert colorbar.norm.vmin == np.float64(heights.min())
    assert colorbar.norm.vmax == np.float64(heights.max())
    assert heights.max() - heights.min() > 2.0  # the scale spans the rig's rings

    labels = _camera_labels(fig, rig)
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    boxes = [text.get_window_extent(renderer) for _, text in labels]
    for (a, box_a), (b, box_b) in itertools.combinations(enumerate(boxes), 2):
        assert not box_a.overlaps(box_b), (labels[a][1].get_text(), labels[b][1].get_text())
    for (k, text), box in zip(labels, boxes, strict=True):
        inside = fig.axes[k].get_window_extent(renderer)
        assert inside.contains(box.x0, box.y0) and inside.contains(box.x1, box.y1)
        # each label is anchored at its own camera's centre in that view
        plane = [0, 1] if k == 0 else [0, 2]
        np.testing.assert_allclose(text.xy, centres[text.get_text()][plane], atol=1e-6)
    top = {text.get_text() for k, text in labels if k == 0}
    either = {text.get_text() for _, text in labels}
    assert len(top) >= 45, f"only {len(top)} of 50 cameras labelled in the top view"
    assert len(either) >= 48
    assert f"{len(top)} labelled" in fig.axes[0].get_title()


def test_a_small_rig_labels_every_camera(tmp_path: Path) -> None:
    rig = small_sim_rig(n_cameras=8)
    fig = draw_layout(rig, tmp_path / "small.png", dpi=60)
    top = {text.get_text() for k, text in _camera_labels(fig, rig) if k == 0}
    assert top == {cam.id for cam in rig.cameras}
    assert len(_colorbars(fig)) == 1
