"""The whole frame: 50 rendered views of the posed MakeHuman body -> a closed mesh, measured
against the true posed mesh; and every per-frame failure as a typed error."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from drivers.config import load_rig
from drivers.sim.actions import make_action
from drivers.sim.body import BODY_SHAPES, BodyModel, load_body_asset
from drivers.sim.render import Renderer, SurfaceMesh
from stc_service.jobs.capture_io import camera_calibs
from stc_service.reconstruction.errors import FailureReason, ReconstructionError
from stc_service.reconstruction.hull import VolumeBox
from stc_service.reconstruction.metrics import surface_distance
from stc_service.reconstruction.pipeline import (
    STAGES,
    FrameMesh,
    ReconstructionParams,
    fast_params,
    reconstruct_frame,
    windowed_silhouettes,
)
from stc_service.reconstruction.silhouette import silhouette

SIM_50 = Path(__file__).resolve().parent.parent / "rig_config" / "sim-50.yaml"
NO_REFINE = ReconstructionParams(refine=None)


@pytest.fixture(scope="module")
def frame() -> dict[str, object]:
    """Arms down (the armpits are the hard part) at the start of arm-stretch, 50 views."""
    rig = load_rig(SIM_50, render_scale=0.25)
    body = BodyModel(load_body_asset(), BODY_SHAPES["default"])
    posed = body.pose(make_action("arm-stretch", body).pose_at(0.3))
    mesh = SurfaceMesh(posed.vertices, posed.faces, posed.texcoords, posed.material)
    renderer = Renderer(rig.cameras, seed=5)
    images, masks = renderer.render_with_masks(mesh, 0)
    return {
        "images": images,
        "masks": masks,
        "plates": {c.id: renderer.clean_plate(c.id) for c in rig.cameras},
        "cameras": camera_calibs(rig),
        "truth": (posed.vertices.astype(np.float64), posed.faces),
    }


def _distance(result: FrameMesh, frame: dict) -> float:
    vertices, faces = frame["truth"]
    measured = surface_distance(
        result.vertices, result.faces, vertices, faces, rng=np.random.default_rng(0)
    )
    return measured.symmetric


def test_fifty_views_give_a_closed_mesh_within_six_millimetres(frame: dict) -> None:
    result = reconstruct_frame(frame["images"], frame["plates"], frame["cameras"])
    assert _distance(result, frame) <= 0.006
    assert result.stats.watertight
    assert len(result.stats.views_used) == 50 and not result.stats.views_missing
    assert set(STAGES) <= set(result.timings) and result.timings["total"] > 0
    assert set(result.cpu_s) == set(result.minor_faults) == set(result.timings)
    assert 0 < result.cpu_s["total"] <= result.timings["total"] * 1.02 + 0.005  # one thread
    assert result.stats.counts["surface_points"] > 10000
    # the body's own size: standing, about 1.7 m tall, feet on the floor
    assert result.vertices[:, 2].min() == pytest.approx(0.0, abs=0.01)
    assert 1.6 < result.vertices[:, 2].max() < 1.8


def test_silhouettes_of_the_rendered_views_are_right(frame: dict) -> None:
    wrong = total = 0
    for cam_id, truth in frame["masks"].items():
        mask = silhouette(frame["images"][cam_id], frame["plates"][cam_id])
        wrong += int((mask != truth).sum())
        total += int(truth.sum())
    assert wrong / total < 0.005


def test_five_missing_views_stay_within_six_millimetres(frame: dict) -> None:
    rng = np.random.default_rng(7)
    missing = set(rng.choice(sorted(frame["images"]), size=5, replace=False))
    images = {k: v for k, v in frame["images"].items() if k not in missing}
    result = reconstruct_frame(images, frame["plates"], frame["cameras"])
    assert set(result.stats.views_missing) == missing
    assert _distance(result, frame) <= 0.006
    assert result.stats.watertight


def test_a_corrupted_image_is_dropped_by_default_or_fails_the_frame_when_strict(
    frame: dict,
) -> None:
    images = dict(frame["images"])
    noise = np.random.default_rng(1).integers(0, 256, images["cam07"].shape, dtype=np.uint8)
    images["cam07"] = noise
    strict = replace(NO_REFINE, on_bad_view="fail")
    with pytest.raises(ReconstructionError, match="cam07") as info:
        reconstruct_frame(images, frame["plates"], frame["cameras"], strict)
    assert info.value.reason is FailureReason.CORRUPTED_IMAGE
    one_bad = reconstruct_frame(images, frame["plates"], frame["cameras"], NO_REFINE)
    assert set(one_bad.stats.views_dropped) == {"cam07"}  # 1 of 50 dropped and recorded
    assert "noise" in one_bad.stats.views_dropped["cam07"]
    images["cam11"] = images["cam11"][:100]  # truncated
    result = reconstruct_frame(images, frame["plates"], frame["cameras"], NO_REFINE)
    assert set(result.stats.views_dropped) == {"cam07", "cam11"}
    assert _distance(result, frame) <= 0.006


def test_empty_frame_sets_are_errors(frame: dict) -> None:
    for images in ({}, {"not-a-camera": frame["images"]["cam00"]}):
        with pytest.raises(ReconstructionError) as info:
            reconstruct_frame(images, frame["plates"], frame["cameras"])
        assert info.value.reason is FailureReason.EMPTY_FRAME_SET


def test_nobody_in_the_studio_is_an_error(frame: dict) -> None:
    with pytest.raises(ReconstructionError) as info:
        reconstruct_frame(frame["plates"], frame["plates"], frame["cameras"])
    assert info.value.reason is FailureReason.NO_PERSON


def test_person_half_outside_the_volume_is_an_error(frame: dict) -> None:
    # the volume's +x side cuts the body down the middle
    half = replace(NO_REFINE, volume=VolumeBox((-1.0, -1.0, 0.0), (0.0, 1.0, 2.3)))
    with pytest.raises(ReconstructionError, match=r"\+x") as info:
        reconstruct_frame(frame["images"], frame["plates"], frame["cameras"], half)
    assert info.value.reason is FailureReason.OUTSIDE_VOLUME


def test_the_error_keeps_its_reason_across_pickling() -> None:
    import pickle

    error = ReconstructionError(FailureReason.OUTSIDE_VOLUME, "the person reaches past +x")
    copy = pickle.loads(pickle.dumps(error))
    assert copy.reason is FailureReason.OUTSIDE_VOLUME and str(copy) == str(error)


def test_garbled_transfer_detector_separates_noise_from_real_views() -> None:
    from drivers.sim.faults import FaultConfig
    from stc_service.reconstruction.pipeline import MAX_GARBLED_FRACTION, garbled_fraction

    rng = np.random.default_rng(3)
    ramp = np.tile(np.linspace(0, 255, 320, dtype=np.uint8)[None, :, None], (240, 1, 3))
    rows, cols = np.indices((240, 320)) // 8
    checker = ((rows + cols) % 2 * 255).astype(np.uint8)  # a full-contrast board, 8 px squares
    noisy = np.clip(ramp + rng.normal(0, 6, ramp.shape), 0, 255).astype(np.uint8)
    for real in (ramp, checker, noisy):
        assert garbled_fraction(real) < MAX_GARBLED_FRACTION / 2
    for seed in range(5):
        broken = FaultConfig().corrupt_image(noisy, np.random.default_rng(seed))
        assert garbled_fraction(broken) > 2 * MAX_GARBLED_FRACTION


def test_the_fast_path_meets_the_reference_paths_bounds(frame: dict) -> None:
    """Coarse-to-fine silhouettes, marching cubes, no refinement: held to the bounds the
    reference path meets on this frame (silhouettes within 0.5 % of the true person
    pixels, the mesh within 6 mm of the true surface)."""
    fast = fast_params()
    windows = windowed_silhouettes(frame["images"], frame["plates"], frame["cameras"], fast, {})
    assert set(windows) == set(frame["masks"])
    wrong = sum(int((windows[c].full_mask() != m).sum()) for c, m in frame["masks"].items())
    assert wrong < 0.005 * sum(int(m.sum()) for m in frame["masks"].values())
    result = reconstruct_frame(frame["images"], frame["plates"], frame["cameras"], fast)
    assert result.stats.watertight and len(result.stats.views_used) == 50
    assert _distance(result, frame) <= 0.006
    assert 1.6 < result.vertices[:, 2].max() < 1.8


def test_the_fast_path_on_two_threads_gives_the_same_mesh(frame: dict) -> None:
    """``threads=2`` (views and hull points side by side) changes the time, not a pixel
    of a silhouette nor the mesh. (Two runs of the same frame on one thread already give
    signed distances up to 1e-6 px apart on a few views, with equal masks, on the commit
    before the threads too: the distances and vertices are compared to that.)"""
    args = (frame["images"], frame["plates"], frame["cameras"])
    one, two = fast_params(), replace(fast_params(), threads=2)
    windows = {n: windowed_silhouettes(*args, p, {}) for n, p in ((1, one), (2, two))}
    assert len(windows[2]) == 50
    for cam_id, found in windows[1].items():
        assert found.window == windows[2][cam_id].window
        assert np.array_equal(found.mask, windows[2][cam_id].mask)
        np.testing.assert_allclose(
            found.signed_distance, windows[2][cam_id].signed_distance, atol=1e-5
        )
    serial, threaded = (reconstruct_frame(*args, p) for p in (one, two))
    assert serial.faces.shape == threaded.faces.shape
    np.testing.assert_allclose(serial.vertices, threaded.vertices, atol=1e-6)
    with pytest.raises(ValueError, match="threads"):
        replace(one, threads=0)
