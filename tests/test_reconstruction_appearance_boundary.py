"""The outline decided by colour (``boundary.py``): a drawn person on a noisy textured plate
with a silhouette one pixel too wide, the slack taken off; a person of the plate's colour
and a thin part with nothing distinct beside it left alone; then the pipeline's step on
the rendered sim rig, where the rim of extra pixels is most of the wrong ones."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

from drivers.config import load_rig
from drivers.sim.appearance_sweep import SweepCase, render_case
from stc_service.jobs.capture_io import camera_calibs, volume_box
from stc_service.reconstruction.boundary import BoundaryParams, decided_outline, large_enough
from stc_service.reconstruction.pipeline import ReconstructionParams, silhouettes_of
from tests.silhouette_checks import drawn_person, median_missing_extra


def _scene(seed: int, person_rgb: tuple[int, int, int]) -> tuple[np.ndarray, ...]:
    """image, plate, disc of :func:`drawn_person` without the arm."""
    return drawn_person(seed, person_rgb, with_arm=False)[:3]


@pytest.mark.parametrize("seed", [0, 1])
def test_a_silhouette_a_pixel_too_wide_loses_its_slack(seed: int) -> None:
    """The disc's silhouette grown by one and by two pixels (the hull's voxel of slack):
    every slack pixel goes, every pixel of the disc stays."""
    image, plate, disc = _scene(seed, (200, 60, 40))
    for grow in (1, 2):
        mask = ndimage.binary_dilation(disc, iterations=grow)
        decided = decided_outline(image, plate, mask, BoundaryParams())
        assert (mask & ~disc).sum() > 60 * grow
        assert np.array_equal(decided, disc)


def test_a_person_of_the_plates_colour_keeps_the_slack() -> None:
    """A disc of the plate's own colours: the slack's colours cannot be told from the
    person's, and the silhouette is left as it was."""
    _, plate, disc = _scene(3, (110, 110, 110))
    rng = np.random.default_rng(3)
    image = np.clip(plate + rng.normal(0.0, 2.0, plate.shape), 0, 255).astype(np.uint8)
    mask = ndimage.binary_dilation(disc)
    assert np.array_equal(decided_outline(image, plate, mask, BoundaryParams()), mask)


def test_a_thin_part_of_the_plates_colour_away_from_the_person_stays() -> None:
    """A limb two pixels wide in the plate's colour, farther from the disc than the
    step looks: nothing beside it says what the person looks like, so it stays (the
    outline step's rim rule cut such limbs from the hull)."""
    image, plate, disc = _scene(4, (200, 60, 40))
    limb = np.zeros_like(disc)
    limb[8:56, 52:54] = True
    mask = disc | limb
    decided = decided_outline(image, plate, mask, BoundaryParams())
    assert decided[limb].all()
    assert decided[disc].all()


def test_the_step_runs_only_on_silhouettes_large_enough() -> None:
    """The median view's area decides: a person of 500 px a view (the sim rig at 1/8) is
    too small for a 2 px band, one of 2000 px (1/4) is not; no views, no step."""
    params = BoundaryParams()
    small = {f"cam{k}": np.zeros((40, 40), bool) for k in range(3)}
    for mask in small.values():
        mask[:25, :20] = True  # 500 px
    large = {k: np.ones((50, 40), bool) for k in small}  # 2000 px
    assert not large_enough(small, params)
    assert large_enough(large, params)
    assert not large_enough({}, params)
    assert large_enough(small, BoundaryParams(min_median_area_px=0))


SIM_50 = Path(__file__).resolve().parent.parent / "rig_config" / "sim-50.yaml"


def test_the_rendered_rim_of_extra_pixels_is_taken_off() -> None:
    """All 50 sim cameras at 1/8 on grey/mottled (the case the step was chosen on, at 1/4;
    on at 1/8 here, where it is off by default: ``min_median_area_px``): the
    colour-informed step's silhouettes hold a rim of extra pixels; the step takes the
    median view's extra pixels down by a third or more (measured 3.8 -> 2.1 %), costs at
    most 0.15 point of missing pixels, and only removes. The default studio, where the
    views agree, keeps its silhouettes to the pixel."""
    rig = load_rig(SIM_50, render_scale=0.125)
    cameras = camera_calibs(rig)
    # fill=None: the first reconstruction attempt, before any cross-view fill; the step is
    # opt-in, and at 1/8 off even then (min_median_area_px): on here at a small size
    default = ReconstructionParams(volume=volume_box(rig), refine=None, fill=None)
    assert default.boundary is None
    after = replace(default, boundary=BoundaryParams(min_median_area_px=0))
    before = replace(after, boundary=None)
    (frame,) = render_case(SweepCase("grey", "mottled"), rig, [1.0])
    old, _ = silhouettes_of(frame.images, frame.plates, cameras, before, {})
    new, _ = silhouettes_of(frame.images, frame.plates, cameras, after, {})
    old_missing, old_extra = median_missing_extra(old, frame.masks)
    new_missing, new_extra = median_missing_extra(new, frame.masks)
    assert old_extra > 0.01
    assert new_extra < 0.67 * old_extra
    assert new_missing < old_missing + 0.0015  # measured: +0.09 point
    assert all((new[c] & ~old[c]).sum() == 0 for c in old)

    (clean,) = render_case(SweepCase("default", "default"), rig, [1.0])
    old, _ = silhouettes_of(clean.images, clean.plates, cameras, before, {})
    new, _ = silhouettes_of(clean.images, clean.plates, cameras, after, {})
    assert all(np.array_equal(old[c], new[c]) for c in old)
