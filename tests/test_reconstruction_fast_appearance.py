"""The fast path (``fast_params``) in a studio it was not tuned on (``fast_appearance.py``).

Rendered on all 50 cameras of the sim rig at 0.125 scale (256x136), one frame; the fast
path's windowed silhouettes run none of issue 12's appearance steps, so where the
colour-informed step's band gate opens on them the frame's silhouettes are made again on
the whole images.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from drivers.config import load_rig
from drivers.sim.appearance_sweep import RenderedFrame, SweepCase, render_case
from stc_service.jobs.capture_io import camera_calibs, volume_box
from stc_service.reconstruction.calib import CameraCalib
from stc_service.reconstruction.errors import ReconstructionError
from stc_service.reconstruction.metrics import surface_distance
from stc_service.reconstruction.pipeline import (
    ReconstructionParams,
    _redo_on_whole_images,
    fast_params,
    reconstruct_frame,
    windowed_silhouettes,
)

SIM_50 = Path(__file__).resolve().parent.parent / "rig_config" / "sim-50.yaml"
SCALE = 0.125
REFERENCE_CM = 0.96
"""The reference path's surface distance on this frame (``bench_appearance_fast.py
--scale 0.125 --cases 2``; docs/appearance.md, eighth round, the fast path)."""


def _surface_cm(mesh_vertices: np.ndarray, mesh_faces: np.ndarray, frame: RenderedFrame) -> float:
    found = surface_distance(
        mesh_vertices, mesh_faces, frame.vertices, frame.faces, rng=np.random.default_rng(0)
    )
    return 100.0 * found.symmetric


@pytest.fixture(scope="module")
def backdrop_suit() -> tuple[RenderedFrame, tuple[CameraCalib, ...], ReconstructionParams]:
    rig = load_rig(SIM_50, render_scale=SCALE)
    (frame,) = render_case(SweepCase("grey", "backdrop", "broad"), rig, [1.0])
    fast = fast_params(ReconstructionParams(volume=volume_box(rig), refine=None))
    return frame, camera_calibs(rig), fast


def test_a_suit_of_the_backdrops_colour_on_the_fast_path_comes_back_like_the_reference(  # type: ignore[no-untyped-def]
    backdrop_suit,
) -> None:
    """The grey suit in the grey studio: the windows lose most of it in the median view
    (the wall behind it matches within the noise) and today's fast path does not
    reconstruct the frame; the band gate opens on those windows, and the frame made again
    on the whole images comes back within 0.25 cm of the reference path's surface."""
    frame, cameras, fast = backdrop_suit
    assert fast.coarse_to_fine is not None
    first = replace(fast, fill=None)
    windows = windowed_silhouettes(frame.images, frame.plates, cameras, first, {})
    missing = [
        float((truth & ~windows[cam].full_mask()).sum() / truth.sum())
        for cam, truth in frame.masks.items()
    ]
    assert np.median(missing) > 0.2
    assert _redo_on_whole_images(frame.images, frame.plates, cameras, windows, first)

    before = replace(
        fast, coarse_to_fine=replace(fast.coarse_to_fine, redo_where_views_disagree=False)
    )
    try:
        today = reconstruct_frame(frame.images, frame.plates, cameras, before)
    except ReconstructionError:
        pass
    else:
        assert _surface_cm(today.vertices, today.faces, frame) > REFERENCE_CM + 1.0

    mesh = reconstruct_frame(frame.images, frame.plates, cameras, fast)
    assert _surface_cm(mesh.vertices, mesh.faces, frame) <= REFERENCE_CM + 0.25


def test_the_default_studios_fast_frame_is_left_as_it_was() -> None:
    """The product's own studio at 0.25 scale: the views agree, the band gate stays shut
    on the windows, and the fast path's mesh is the one it makes without the gate, to the
    bit (the windows are not redone)."""
    rig = load_rig(SIM_50, render_scale=0.25)
    cameras = camera_calibs(rig)
    (frame,) = render_case(SweepCase("default", "default"), rig, [1.0])
    fast = fast_params(ReconstructionParams(volume=volume_box(rig), refine=None))
    assert fast.coarse_to_fine is not None
    first = replace(fast, fill=None)
    windows = windowed_silhouettes(frame.images, frame.plates, cameras, first, {})
    assert not _redo_on_whole_images(frame.images, frame.plates, cameras, windows, first)
    without = replace(
        fast, coarse_to_fine=replace(fast.coarse_to_fine, redo_where_views_disagree=False)
    )
    mesh = reconstruct_frame(frame.images, frame.plates, cameras, fast)
    same = reconstruct_frame(frame.images, frame.plates, cameras, without)
    np.testing.assert_array_equal(mesh.vertices, same.vertices)
    np.testing.assert_array_equal(mesh.faces, same.faces)
    assert _surface_cm(mesh.vertices, mesh.faces, frame) < 0.4
