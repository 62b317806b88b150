"""Silhouettes in studios they were not tuned on, and a hull that says when it fell apart.

Every case is rendered on all 50 cameras of the sim rig at 0.125 scale (256x136), one
frame; the baseline is the colour model alone (any darker pixel of the plate's hue is a
shadow, fixed thresholds, no floor vote, no cross-view filling). The full sweep, at 0.25
and with meshes, is ``benchmarks/bench_appearance.py``.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from drivers.config import load_rig
from drivers.sim.appearance_sweep import SweepCase, render_case
from drivers.sim.body import GT_JOINT_NAMES
from stc_service.jobs.capture_io import camera_calibs, volume_box
from stc_service.reconstruction.calib import CameraCalib
from stc_service.reconstruction.consistency import check_hull
from stc_service.reconstruction.contact_sheet import contact_sheet
from stc_service.reconstruction.errors import FailureReason, ReconstructionError
from stc_service.reconstruction.hull import SilhouetteView, visual_hull
from stc_service.reconstruction.pipeline import (
    ReconstructionParams,
    reconstruct_frame,
    reconstruction_attempts,
    silhouettes_of,
)

SIM_50 = Path(__file__).resolve().parent.parent / "rig_config" / "sim-50.yaml"
SCALE = 0.125


@pytest.fixture(scope="module")
def rig_and_params() -> tuple[object, tuple[CameraCalib, ...], ReconstructionParams]:
    rig = load_rig(SIM_50, render_scale=SCALE)
    params = ReconstructionParams(volume=volume_box(rig), refine=None)
    return rig, camera_calibs(rig), params


def _baseline(params: ReconstructionParams) -> ReconstructionParams:
    return replace(
        params,
        floor_shadow=None,
        adapt_noise=False,
        fill=None,
        consistency=None,
        informative=None,
    )


def _errors(masks: dict[str, np.ndarray], truth: dict[str, np.ndarray]) -> tuple[float, float]:
    """Median over views of missing and of extra pixels, fractions of the person's pixels."""
    missing = [float((t & ~masks[c]).sum() / t.sum()) for c, t in truth.items()]
    extra = [float((masks[c] & ~t).sum() / t.sum()) for c, t in truth.items()]
    return float(np.median(missing)), float(np.median(extra))


def test_dark_patches_of_the_backdrop_hue_stay_on_the_person(rig_and_params) -> None:  # type: ignore[no-untyped-def]
    """The issue's take: blue-grey and tan patches in a grey studio. The silhouettes are
    those ``reconstruct_frame`` meshes (no fill: with the colour-informed carving the hull
    holds); the patches the wall hides come back from the views that saw them against the
    floor, at the price of a rim of slack where no view can tell the blue-grey patches from
    the grey studio (measured: missing 0.5 %, extra 5.8 %, median view; mesh 0.90 cm)."""
    rig, cameras, params = rig_and_params
    (frame,) = render_case(SweepCase("grey", "mottled"), rig, [1.0])
    before, _ = silhouettes_of(frame.images, frame.plates, cameras, _baseline(params), {})
    after, _ = silhouettes_of(frame.images, frame.plates, cameras, replace(params, fill=None), {})
    missing_before, _ = _errors(before, frame.masks)
    missing_after, extra_after = _errors(after, frame.masks)
    assert missing_before > 0.15  # the issue: 15-26 % of the person missing
    # at this scale a pixel is 2.5 cm: the edges alone are a few per cent (3 % at 0.25)
    assert missing_after < 0.1 * missing_before and missing_after < 0.02
    assert extra_after < 0.08


@pytest.fixture(scope="module")
def hard_light_frame(rig_and_params):  # type: ignore[no-untyped-def]
    """One hard key light low in the sky, low ambient, a black suit, motion blur."""
    rig, _, _ = rig_and_params
    (frame,) = render_case(SweepCase("hard-light", "dark", "tall-male"), rig, [1.0])
    return frame


def test_a_hard_floor_shadow_is_background_but_a_black_suit_is_not(  # type: ignore[no-untyped-def]
    rig_and_params, hard_light_frame
) -> None:
    """One hard key light, low ambient: the shadow is darker than the colour model allows."""
    rig, cameras, params = rig_and_params
    frame = hard_light_frame
    before, _ = silhouettes_of(frame.images, frame.plates, cameras, _baseline(params), {})
    # what reconstruct_frame meshes: no fill (its hull holds)
    after, _ = silhouettes_of(frame.images, frame.plates, cameras, replace(params, fill=None), {})
    _, extra_before = _errors(before, frame.masks)
    missing_after, extra_after = _errors(after, frame.masks)
    assert extra_before > 0.1  # the shadow counted as the person
    # missing 2.9 % -> 3.05 % (extra 2.4 % -> 1.9 %) when the shadow beside a leg counted
    # as shadow again (the rim test below): at this scale a pixel is 2.5 cm
    assert extra_after < 0.04 and missing_after < 0.035


def _trunk_masks(
    joints: np.ndarray, cameras: tuple[CameraCalib, ...], radius: float = 0.16
) -> dict[str, np.ndarray]:
    """Pixels of each view within ``radius`` of the hip-to-shoulder segment."""
    hip = joints[GT_JOINT_NAMES.index("hip_center")]
    top = joints[GT_JOINT_NAMES.index("shoulder_center")]
    rng = np.random.default_rng(0)
    s = rng.random(20000)[:, None]
    offsets = rng.normal(size=(20000, 3))
    offsets *= radius * rng.random(20000)[:, None] / np.linalg.norm(offsets, axis=1)[:, None]
    points = (hip + s * (top - hip) + offsets).astype(np.float32)
    out = {}
    for cam in cameras:
        uv, _, valid = cam.project(points)
        mask = np.zeros(cam.shape, np.uint8)
        col = np.rint(uv[valid, 0]).astype(int).clip(0, cam.width - 1)
        row = np.rint(uv[valid, 1]).astype(int).clip(0, cam.height - 1)
        mask[row, col] = 1
        out[cam.id] = cv2.dilate(mask, np.ones((3, 3), np.uint8)).astype(bool)
    return out


def test_a_trunk_missing_from_most_views_fails_as_a_collapsed_hull(rig_and_params) -> None:  # type: ignore[no-untyped-def]
    rig, cameras, params = rig_and_params
    (frame,) = render_case(SweepCase("default", "default"), rig, [0.3])
    masks, sdfs = silhouettes_of(frame.images, frame.plates, cameras, params, {})
    views = [SilhouetteView(cam, sdfs[cam.id]) for cam in cameras]
    intact = check_hull(visual_hull(views, params.volume, params.hull), views, params.volume)
    assert len(intact.views_missing_trunk) <= 2
    assert intact.volume > 0.35 * intact.loose_volume

    trunk = _trunk_masks(frame.joints, cameras)
    images = dict(frame.images)
    erased = [cam.id for k, cam in enumerate(cameras) if k % 10 < 7]  # 35 of 50 views
    for cam_id in erased:
        image = images[cam_id].copy()
        image[trunk[cam_id]] = frame.plates[cam_id][trunk[cam_id]]
        images[cam_id] = image
    # the most tolerant fill only: a larger tolerance keeps more, so if it collapses the
    # smaller ones of the default ladder do too (two reconstructions instead of four)
    assert params.fill is not None
    most_tolerant = replace(
        params, fill=replace(params.fill, collapse_fractions=(max(params.fill.collapse_fractions),))
    )
    with pytest.raises(ReconstructionError) as caught:
        reconstruct_frame(images, frame.plates, cameras, most_tolerant)
    assert caught.value.reason is FailureReason.HULL_COLLAPSED
    assert "silhouettes disagree: the hull fell apart" in str(caught.value)
    n_missing = int(str(caught.value).split(" views miss the trunk")[0].rsplit(" ", 1)[1])
    assert 25 <= n_missing <= 40  # about the 35 views erased

    masks, _ = silhouettes_of(images, frame.plates, cameras, params, {})
    sheet = contact_sheet(images, masks, cameras, None, tile_width=64)
    assert sheet.shape[1] == 8 * 64 and sheet.dtype == np.uint8


def test_the_floor_vote_adds_no_rim_along_the_legs_in_the_default_studio(rig_and_params) -> None:  # type: ignore[no-untyped-def]
    """The legs stand in their own shadow: the floor pixel beside a leg is still shadow.

    The vote's blurred ratio next to a dark trouser leg is darker than the shadow's, so
    before the unblurred ratio was also tried, a one-pixel rim along both legs counted as
    the person (extra pixels 0.07 % -> 0.9 % of the person's pixels at 0.25 scale). The
    fill's gate (``FillParams.min_median_gap``) is shown at 0.25 by bench_appearance only:
    at this scale the slack is a larger fraction of a view and the gate does not engage.
    """
    rig, cameras, params = rig_and_params
    (frame,) = render_case(SweepCase("default", "default"), rig, [1.0])
    before, _ = silhouettes_of(frame.images, frame.plates, cameras, _baseline(params), {})
    vote_only = replace(params, fill=None, consistency=None)
    after, _ = silhouettes_of(frame.images, frame.plates, cameras, vote_only, {})
    _, extra_before = _errors(before, frame.masks)
    missing_after, extra_after = _errors(after, frame.masks)
    assert extra_after < 1.5 * extra_before + 0.001
    assert missing_after < 0.01


def test_the_black_suit_in_front_of_its_own_shadow_stays_the_person(  # type: ignore[no-untyped-def]
    rig_and_params, hard_light_frame
) -> None:
    """The regression of the floor vote: a black-suit pixel whose ray ends on a shadowed
    floor cell was explained as that shadow (the suit's edge, lifted by the blur, fitted the
    cell's ratio), and the noisiest cameras lost the arms against a shadowed wall. The
    second pass (the first pass's body is no shadow), the limit on a pixel's own ratio and
    thresholds growing as the square root of the noise restore it; trimming to the tolerant
    hull drops the shadow tips a single view kept. Measured at this scale: missing 3.05 % ->
    1.41 % (median view), worst view 102 % -> 11 % of the person's pixels.
    """
    _, cameras, params = rig_and_params
    frame = hard_light_frame
    assert params.floor_shadow is not None
    # what reconstruct_frame meshes (its hull stands), without the colour-informed carving
    # (which engages here: tests/test_reconstruction_informative.py, docs/appearance.md)
    params = replace(params, fill=None, informative=None)
    previous = replace(
        params,
        silhouette=replace(params.silhouette, noise_exponent=1.0),
        floor_shadow=replace(
            params.floor_shadow, margin=1.6, own_ratio_slack=None, body_missed_fraction=None
        ),
        trim=None,
    )
    before, _ = silhouettes_of(frame.images, frame.plates, cameras, previous, {})
    after, _ = silhouettes_of(frame.images, frame.plates, cameras, params, {})
    missing_before, _ = _errors(before, frame.masks)
    missing_after, extra_after = _errors(after, frame.masks)
    worst_before = max(float((before[c] ^ t).sum() / t.sum()) for c, t in frame.masks.items())
    worst_after = max(float((after[c] ^ t).sum() / t.sum()) for c, t in frame.masks.items())
    assert missing_before > 0.025 and worst_before > 0.5
    assert missing_after < 0.6 * missing_before and missing_after < 0.02
    assert extra_after < 0.01 and worst_after < 0.15


def test_a_collapsed_hull_is_filled_at_a_larger_tolerance_until_it_holds(  # type: ignore[no-untyped-def]
    rig_and_params,
) -> None:
    """Hard light on a mottled suit: its darker patches vanish in more views than the
    fill's first tenth tolerates, so that hull still falls apart; the next rung (a third)
    fills it and the hull holds."""
    rig, cameras, params = rig_and_params
    # the ladder on the plates alone: with the colour-informed carving the first hull holds
    params = replace(params, informative=None)
    attempts = reconstruction_attempts(params)
    assert attempts[0].fill is None  # no fill unless the hull collapses
    assert [a.fill.missed_fraction for a in attempts[1:] if a.fill] == [0.1, 0.33, 0.5]
    assert not any(a.fill_only_on_collapse for a in attempts)  # each one reconstruction
    (frame,) = render_case(SweepCase("hard-light", "mottled", "broad"), rig, [1.0])
    outcome = {}
    for attempt in attempts[1:3]:
        assert attempt.fill is not None
        masks, sdfs = silhouettes_of(frame.images, frame.plates, cameras, attempt, {})
        views = [SilhouetteView(cam, sdfs[cam.id]) for cam in cameras]
        hull = visual_hull(views, params.volume, params.hull)
        try:
            check_hull(hull, views, params.volume)
            held = True
        except ReconstructionError as exc:
            assert exc.reason is FailureReason.HULL_COLLAPSED
            held = False
        outcome[attempt.fill.missed_fraction] = (held, *_errors(masks, frame.masks))
    assert outcome[0.1][0] is False and outcome[0.33][0] is True, outcome
    missing_tenth, missing_third = outcome[0.1][1], outcome[0.33][1]
    assert missing_third < 0.6 * missing_tenth, outcome
    assert outcome[0.33][2] < 0.06, outcome  # what the larger tolerance adds wrongly
