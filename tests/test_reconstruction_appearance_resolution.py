"""The colour-informed rule at the product's resolutions (``informative.at_resolution``).

The sim rig's cameras at 1/8 scale see a 2 cm voxel as 0.8 px, at 1/4 as 1.6 px: the
rule's finest voxel follows the images, so what it brings back tiles the pixels.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from drivers.config import load_rig
from drivers.sim.appearance_sweep import SweepCase, render_case
from stc_service.jobs.capture_io import camera_calibs, volume_box
from stc_service.reconstruction.informative import (
    TAKE_GAINS,
    InformativeParams,
    at_resolution,
    informative_silhouettes,
)
from stc_service.reconstruction.pipeline import ReconstructionParams, silhouettes_of
from stc_service.reconstruction.silhouette import noise_scale
from tests.silhouette_checks import median_missing_extra

SIM_50 = Path(__file__).resolve().parent.parent / "rig_config" / "sim-50.yaml"


@pytest.mark.parametrize(
    ("scale", "voxel", "levels"), [(0.125, 0.02, 3), (0.25, 0.01, 4), (0.5, 0.005, 5)]
)
def test_the_rules_finest_voxel_follows_the_images_resolution(
    scale: float, voxel: float, levels: int
) -> None:
    """About a pixel wide at the cameras' median distance, the coarsest level kept at
    8 cm; at 1/8 scale the rule is the one the earlier rounds tuned (2 cm)."""
    rig = load_rig(SIM_50, render_scale=scale)
    params = InformativeParams()
    found = at_resolution(params, camera_calibs(rig), volume_box(rig))
    assert found.voxel_size == pytest.approx(voxel)
    assert found.levels == levels
    assert found.voxel_size * 2 ** (found.levels - 1) == pytest.approx(0.08)
    fixed = replace(params, voxel_px=None)
    assert at_resolution(fixed, camera_calibs(rig), volume_box(rig)) == fixed


def test_a_suit_of_the_backdrops_colour_comes_back_at_quarter_scale() -> None:
    """grey / backdrop / broad at 1/4: the plates lose a quarter of the suit; the rule on
    2 cm voxels (1.6 px) brings back all but about 5 % of the median view's pixels, on
    voxels of a pixel all but about 1 %."""
    rig = load_rig(SIM_50, render_scale=0.25)
    cameras = camera_calibs(rig)
    params = ReconstructionParams(volume=volume_box(rig), refine=None, fill=None)
    (frame,) = render_case(SweepCase("grey", "backdrop", "broad"), rig, [1.0])
    masks, _ = silhouettes_of(
        frame.images, frame.plates, cameras, replace(params, informative=None, outline=None), {}
    )
    gains = TAKE_GAINS(frame.plates, cameras, params.volume, InformativeParams().floor_step)
    scales = {c.id: noise_scale(frame.images[c.id], frame.plates[c.id]) for c in cameras}
    missing = {}
    for name, rule in (("fixed", InformativeParams(voxel_px=None)), ("auto", InformativeParams())):
        result = informative_silhouettes(
            frame.images, masks, cameras, params.volume, gains, scales, rule
        )
        missing[name], extra = median_missing_extra(result.masks, frame.masks)
        if name == "auto":
            assert extra < 0.04
    plates_missing, _ = median_missing_extra(masks, frame.masks)
    assert plates_missing > 0.15
    assert missing["fixed"] > 0.03
    assert missing["auto"] < 0.015


@pytest.mark.parametrize("bad", [{"voxel_px": 0.0}, {"voxel_px": -1.0}, {"min_voxel_size": 0.0}])
def test_a_voxel_of_no_width_is_refused_with_the_setting_named(bad: dict[str, float]) -> None:
    with pytest.raises(ValueError, match="InformativeParams"):
        InformativeParams(**bad)  # type: ignore[arg-type]
