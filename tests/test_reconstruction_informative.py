"""Carving only where a view could tell the person from its backdrop (``informative.py``).

Rendered on all 50 cameras of the sim rig at 0.125 scale (256x136), one frame per case;
"plates only" is the silhouette code without the colour-informed carving, in the same test.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from drivers.config import load_rig
from drivers.sim.appearance import studio_look
from drivers.sim.appearance_sweep import SweepCase, render_case
from stc_service.jobs.capture_io import camera_calibs, volume_box
from stc_service.reconstruction.calib import CameraCalib
from stc_service.reconstruction.consistency import check_hull
from stc_service.reconstruction.hull import SilhouetteView, visual_hull
from stc_service.reconstruction.informative import (
    InformativeParams,
    TakeGains,
    camera_gains,
    front_pixels,
    informative_silhouettes,
)
from stc_service.reconstruction.pipeline import (
    ReconstructionParams,
    _add_informative,
    silhouettes_of,
)
from stc_service.reconstruction.silhouette import noise_scale, signed_distance
from tests.silhouette_checks import median_missing_extra

SIM_50 = Path(__file__).resolve().parent.parent / "rig_config" / "sim-50.yaml"
SCALE = 0.125


@pytest.fixture(scope="module")
def rig_and_params() -> tuple[object, tuple[CameraCalib, ...], ReconstructionParams]:
    rig = load_rig(SIM_50, render_scale=SCALE)
    # fill=None: the first reconstruction attempt, before any cross-view fill
    params = ReconstructionParams(volume=volume_box(rig), refine=None, fill=None)
    return rig, camera_calibs(rig), params


def test_the_cameras_gains_are_recovered_from_the_floor_in_the_clean_plates(  # type: ignore[no-untyped-def]
    rig_and_params,
) -> None:
    """The grey studio draws each camera's gain (0.8-1.25) and white balance (+-8 %);
    compared on the floor, the plates give them back relative to the rig's median."""
    rig, cameras, params = rig_and_params
    (frame,) = render_case(SweepCase("grey", "default"), rig, [1.0])
    look = studio_look("grey", len(cameras))
    assert look.responses is not None
    true = np.array([r.factors() for r in look.responses])
    true /= np.median(true, axis=0)
    gains = camera_gains(frame.plates, cameras, params.volume)
    found = np.array([gains[cam.id] for cam in cameras])
    assert np.ptp(true[:, 1]) > 0.3  # the cameras do differ
    assert np.abs(found / true - 1.0).max() < 0.04


def test_a_suit_of_the_backdrops_colour_comes_back_from_the_views_that_see_it(  # type: ignore[no-untyped-def]
    rig_and_params,
) -> None:
    """A suit of the grey backdrop's colour matches the wall within the noise in the views
    with the wall behind it, which lose it (plates only: the hull falls apart); those views
    cannot tell it from the wall, so they carve nothing there, and the views that saw it
    against the floor give it back."""
    rig, cameras, params = rig_and_params
    (frame,) = render_case(SweepCase("grey", "backdrop", "broad"), rig, [1.0])
    plates_only = replace(params, informative=None)
    before, _ = silhouettes_of(frame.images, frame.plates, cameras, plates_only, {})
    after, sdfs = silhouettes_of(frame.images, frame.plates, cameras, params, {})
    missing_before, _ = median_missing_extra(before, frame.masks)
    missing_after, extra_after = median_missing_extra(after, frame.masks)
    assert missing_before > 0.2
    assert missing_after < 0.03 and extra_after < 0.15
    views = [SilhouetteView(cam, sdfs[cam.id]) for cam in cameras]
    agreement = check_hull(visual_hull(views, params.volume, params.hull), views, params.volume)
    true_height = float(np.ptp(frame.vertices[:, 2]))
    assert abs(agreement.height - true_height) < 0.1 * true_height


@pytest.fixture(scope="module")
def hard_light_mottled(rig_and_params):  # type: ignore[no-untyped-def]
    """A mottled suit under one hard light, its plates-only silhouettes, gains and noise."""
    rig, cameras, params = rig_and_params
    (frame,) = render_case(SweepCase("hard-light", "mottled", "broad"), rig, [1.0])
    masks, _ = silhouettes_of(
        frame.images, frame.plates, cameras, replace(params, informative=None), {}
    )
    gains = camera_gains(frame.plates, cameras, params.volume)
    scales = {c.id: noise_scale(frame.images[c.id], frame.plates[c.id]) for c in cameras}
    return frame, masks, gains, scales


def test_a_backdrop_that_matches_one_supporting_colour_does_not_vouch_for_the_slack(  # type: ignore[no-untyped-def]
    rig_and_params, hard_light_mottled
) -> None:
    """A mottled suit under one hard light: beside a limb, the views that support a point
    see the body at different places, so the dark backdrop matches one of their colours
    by chance, and with any one match making a view uninformative (the fourth round) that
    slack survives as extra pixels. A view whose colour matches under a tenth of the
    supporting colours is a weak veto, and a point that more than 15 % of the views weakly
    veto is carved: the slack shrinks, the patches the plates lost stay."""
    _, cameras, params = rig_and_params
    frame, masks, gains, scales = hard_light_mottled
    rules = {
        "any one": InformativeParams(visible_match_fraction=0.0),
        "weak": InformativeParams(matching_fraction=0.1, visible_match_fraction=0.0),
    }
    results = {
        name: informative_silhouettes(
            frame.images, masks, cameras, params.volume, gains, scales, rule
        ).masks
        for name, rule in rules.items()
    }
    missing_plates, _ = median_missing_extra(masks, frame.masks)
    missing_one, extra_one = median_missing_extra(results["any one"], frame.masks)
    missing_weak, extra_weak = median_missing_extra(results["weak"], frame.masks)
    assert missing_plates > 0.08
    assert missing_one < 0.015 and extra_one > 0.12
    assert missing_weak < missing_one + 0.005
    assert extra_weak < 0.85 * extra_one


def test_a_view_adds_only_what_the_views_that_see_the_point_first_see_in_its_colour(  # type: ignore[no-untyped-def]
    rig_and_params, hard_light_mottled
) -> None:
    """The same slack, judged by visibility: a survivor adds a view's pixel only when the
    view sees it first along its ray and records a colour that the supporting views that
    also see it first record (a surface point: one colour up to gain). The slack beside a
    limb is seen by them in front of different parts of the body, so its pixels go; the
    patches the plates lost, seen first by their supporters in their own colour, stay.
    What is added is a part of what the fifth round's rule adds, view by view."""
    _, cameras, params = rig_and_params
    frame, masks, gains, scales = hard_light_mottled
    rules = {
        "fifth round": InformativeParams(visible_match_fraction=0.0),
        "visible": InformativeParams(visible_match_fraction=0.1),
    }
    results = {
        name: informative_silhouettes(
            frame.images, masks, cameras, params.volume, gains, scales, rule
        )
        for name, rule in rules.items()
    }
    before, after = results["fifth round"], results["visible"]
    missing_before, extra_before = median_missing_extra(before.masks, frame.masks)
    missing_after, extra_after = median_missing_extra(after.masks, frame.masks)
    missing_plates, _ = median_missing_extra(masks, frame.masks)
    assert extra_before > 0.12
    assert extra_after < 0.4 * extra_before
    # the lost patches stay: far fewer missing than the plates alone
    assert missing_after < missing_before + 0.015 and missing_after < 0.4 * missing_plates
    assert after.median_gain == before.median_gain  # the rule engages where it did
    assert all(not (after.masks[c] & ~before.masks[c]).any() for c in masks)


def test_the_first_point_along_a_ray_is_the_one_the_view_sees() -> None:
    """Two points on one camera's ray, 0.5 m apart: that camera sees the nearer one first
    (within a depth slack shorter than their distance, both with a longer one); a camera
    looking across the ray sees both."""
    rig = load_rig(SIM_50, render_scale=SCALE)
    cameras = camera_calibs(rig)
    along, across = cameras[0], cameras[len(cameras) // 4]
    centre = np.array([0.0, 0.0, 1.0])
    direction = centre - along.center
    direction /= np.linalg.norm(direction)
    points = np.stack([centre, centre + 0.5 * direction]).astype(np.float32)
    pixel, front = front_pixels([along, across], points, 0.04)
    assert pixel[0, 0] == pixel[0, 1]
    assert front[0].tolist() == [True, False]
    assert pixel[1, 0] != pixel[1, 1] and front[1].all()
    _, front_long = front_pixels([along, across], points, 0.6)
    assert front_long.all()


def test_views_that_already_agree_are_left_as_they_are(rig_and_params) -> None:  # type: ignore[no-untyped-def]
    """The default studio: the rule would add only the slack of the blue jeans against
    the grey-blue wall (well under ``min_median_added``), so every silhouette stays."""
    rig, cameras, params = rig_and_params
    (frame,) = render_case(SweepCase("default", "default"), rig, [1.0])
    masks, _ = silhouettes_of(
        frame.images, frame.plates, cameras, replace(params, informative=None), {}
    )
    gains = camera_gains(frame.plates, cameras, params.volume)
    scales = {c.id: noise_scale(frame.images[c.id], frame.plates[c.id]) for c in cameras}
    # before any voxel work: no view has a pixel beside its silhouette like the person
    gated = informative_silhouettes(frame.images, masks, cameras, params.volume, gains, scales)
    assert gated.band_gain < InformativeParams().min_median_band
    assert not gated.added and len(gated.survivors) == 0
    assert all((gated.masks[c] == masks[c]).all() for c in masks)
    # the rule itself, run past that estimate, would add too little to change anything
    informative = InformativeParams(min_median_band=0.0)
    result = informative_silhouettes(
        frame.images, masks, cameras, params.volume, gains, scales, informative
    )
    assert result.median_gain < informative.min_median_added
    assert not result.added
    assert all((result.masks[c] == masks[c]).all() for c in masks)
    # the rule itself holds the body: its survivors span it from the feet to the raised
    # hands (less the fingertips, thinner than its 2 cm voxels), and no wider
    assert len(result.survivors) > 1000
    lo, hi = result.survivors.min(axis=0), result.survivors.max(axis=0)
    true_lo, true_hi = frame.vertices.min(axis=0), frame.vertices.max(axis=0)
    assert lo[2] < 0.05 and abs(hi[2] - true_hi[2]) < 0.1
    assert (lo[:2] > true_lo[:2] - 0.05).all() and (hi[:2] < true_hi[:2] + 0.05).all()


def test_the_gains_are_computed_once_per_take(rig_and_params) -> None:  # type: ignore[no-untyped-def]
    """The plates are fixed for a take: the same plate arrays give the memo's gains
    without a second computation; other plates (another take) are computed afresh."""
    rig, cameras, params = rig_and_params
    frames = render_case(SweepCase("grey", "default"), rig, [1.0, 1.2])
    memo = TakeGains()
    first = memo(frames[0].plates, cameras, params.volume)
    again = memo(frames[0].plates, cameras, params.volume)
    assert memo.computed == 1 and again is first
    copied = {cam_id: plate.copy() for cam_id, plate in frames[0].plates.items()}
    other = memo(copied, cameras, params.volume)
    assert memo.computed == 2
    direct = camera_gains(copied, cameras, params.volume)
    assert all(np.array_equal(other[c.id], direct[c.id]) for c in cameras)
    assert all(np.array_equal(other[c.id], first[c.id]) for c in cameras)
    darker = {cam_id: (plate // 2).astype(np.uint8) for cam_id, plate in copied.items()}
    assert memo(darker, cameras, params.volume) is not first and memo.computed == 3


@pytest.mark.parametrize(
    "bad",
    [
        {"voxel_size": 0.0},
        {"colour_tolerance": -1.0},
        {"missed_fraction": 1.0},
        {"levels": 0},
        {"band_m": 0.0},
        {"min_median_band": -0.1},
        {"visible_match_fraction": 1.5},
        {"visible_depth_voxels": 0.0},
        {"view_depth_voxels": -1.0},
    ],
)
def test_bad_settings_are_refused_with_the_setting_named(bad: dict[str, float]) -> None:
    with pytest.raises(ValueError, match="InformativeParams"):
        InformativeParams(**bad)  # type: ignore[arg-type]


def test_after_a_cross_view_fill_the_colours_are_not_held_to_one_surface(  # type: ignore[no-untyped-def]
    rig_and_params, hard_light_mottled
) -> None:
    """The fill ladder's silhouettes hold pixels of a tolerant hull that no image showed:
    after a fill the pipeline runs the rule as the fifth round left it (the test of the
    colours the views see first is off); without one, the test changes the silhouettes."""
    _, cameras, params = rig_and_params
    frame, masks, _, scales = hard_light_mottled
    assert params.informative is not None
    off = replace(params, informative=replace(params.informative, visible_match_fraction=0.0))
    runs = {}
    for name, used, filled in (
        ("filled", params, True),
        ("unfilled", params, False),
        ("off", off, False),
    ):
        out = dict(masks)
        sdfs = {c: signed_distance(m) for c, m in masks.items()}
        _add_informative(frame.images, frame.plates, cameras, used, scales, out, sdfs, filled)
        runs[name] = out
    assert all((runs["filled"][c] == runs["off"][c]).all() for c in masks)
    differing = sum(int((runs["unfilled"][c] != runs["off"][c]).sum()) for c in masks)
    assert differing > 1000
