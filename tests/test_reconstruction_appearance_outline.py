"""Outline pixels (``outline.py``): a drawn person on a noisy plate, the silhouette off by
one pixel either way, recovered; a limb too thin to have an inside is left alone; then the
pipeline's step on the rendered sim rig."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from drivers.config import load_rig
from drivers.sim.appearance_sweep import SweepCase, render_case
from stc_service.jobs.capture_io import camera_calibs, volume_box
from stc_service.reconstruction.outline import (
    OutlineParams,
    _refined,
    outline_pixels,
    refined_outline,
)
from stc_service.reconstruction.pipeline import ReconstructionParams, silhouettes_of
from tests.silhouette_checks import drawn_person, median_missing_extra


def _scene(seed: int, person_rgb: tuple[int, int, int]) -> tuple[np.ndarray, ...]:
    """:func:`drawn_person` with its one-pixel arm."""
    return drawn_person(seed, person_rgb, with_arm=True)


def _ring(mask: np.ndarray) -> np.ndarray:
    from scipy import ndimage

    return mask & ~ndimage.binary_erosion(mask)


@pytest.mark.parametrize("seed", [0, 1])
def test_the_outline_a_silhouette_missed_comes_back(seed: int) -> None:
    """The disc's silhouette without its outermost pixel ring: every lost pixel is added
    back, and none of the plate around it."""
    image, plate, disc, arm = _scene(seed, (200, 60, 40))
    truth = disc | arm
    lost = truth & ~_ring(disc) & ~arm
    added = outline_pixels(image, plate, lost, OutlineParams())
    assert not (added & lost).any()
    missing_before = (truth & ~lost).sum()
    missing_after = (truth & ~(lost | added)).sum()
    assert missing_before > 60
    # the arm touches nothing inside: only its pixels beside the disc could come back
    assert (disc & ~(lost | added)).sum() == 0
    assert missing_after <= arm.sum()
    assert (added & ~truth).sum() == 0


@pytest.mark.parametrize("seed", [0, 1])
def test_a_plate_like_rim_is_taken_off_but_a_thin_limb_stays(seed: int) -> None:
    """The silhouette one pixel too wide around the disc (the slack beside a limb) and
    holding an arm one pixel wide of the backdrop's own colour: the slack goes, the arm,
    which has no inside to be compared with, stays."""
    from scipy import ndimage

    image, plate, disc, arm = _scene(seed, (200, 60, 40))
    # the arm in the plate's colour: a garment of the backdrop's hue
    image[arm] = plate[arm]
    slack = ndimage.binary_dilation(disc) & ~disc
    mask = disc | slack | arm
    refined = refined_outline(image, plate, mask, OutlineParams(max_rim_plate_distance=8.0))
    assert (refined & slack).sum() == 0
    assert refined[arm].all()
    assert refined[disc].all()


def test_a_person_of_the_plates_colour_gains_nothing() -> None:
    """A disc of the plate's own colours (within the camera noise): the pixels outside
    its silhouette say nothing, and none is added."""
    image, plate, disc, _ = _scene(3, (110, 110, 110))
    rng = np.random.default_rng(3)
    image = np.clip(plate + rng.normal(0.0, 2.0, plate.shape), 0, 255).astype(np.uint8)
    lost = disc & ~_ring(disc)
    added = outline_pixels(image, plate, lost, OutlineParams())
    assert added.sum() == 0


SIM_50 = Path(__file__).resolve().parent.parent / "rig_config" / "sim-50.yaml"


def test_the_rendered_outline_comes_back_where_the_views_disagree() -> None:
    """All 50 sim cameras at 1/8 (the person about 700 px a view, a third of them on the
    rim). Hard light on the mottled suit: the outline pixels take the median view's missing
    pixels down by more than a third for at most a point more extra, and every pixel they
    add lies outside the sixth round's silhouettes. The default studio, where the views
    agree, keeps its silhouettes to the pixel."""
    rig = load_rig(SIM_50, render_scale=0.125)
    cameras = camera_calibs(rig)
    # fill=None: the first reconstruction attempt, before any cross-view fill; the
    # boundary step after it off (its removals are tested in the boundary tests)
    after = ReconstructionParams(volume=volume_box(rig), refine=None, fill=None, boundary=None)
    assert after.outline == OutlineParams()  # the default
    before = replace(after, outline=None)
    (frame,) = render_case(SweepCase("hard-light", "mottled", "broad"), rig, [1.0])
    old, _ = silhouettes_of(frame.images, frame.plates, cameras, before, {})
    new, _ = silhouettes_of(frame.images, frame.plates, cameras, after, {})
    old_missing, old_extra = median_missing_extra(old, frame.masks)
    new_missing, new_extra = median_missing_extra(new, frame.masks)
    assert old_missing > 0.01
    assert new_missing < 0.67 * old_missing
    assert new_extra < old_extra + 0.01
    assert all((old[c] & ~new[c]).sum() == 0 for c in old)
    assert sum(int((new[c] & ~old[c]).sum()) for c in old) > 100

    (clean,) = render_case(SweepCase("default", "default"), rig, [1.0])
    old, _ = silhouettes_of(clean.images, clean.plates, cameras, before, {})
    new, _ = silhouettes_of(clean.images, clean.plates, cameras, after, {})
    assert all(np.array_equal(old[c], new[c]) for c in old)


def test_the_crop_around_the_silhouette_changes_nothing() -> None:
    """The step runs on a crop two pixels around the silhouette: the same pixels as on
    the whole image, both decisions, including a silhouette across the image's edges."""
    from scipy import ndimage

    image, plate, disc, _ = _scene(5, (200, 60, 40))
    params = OutlineParams(max_rim_plate_distance=8.0)
    lost = disc & ~_ring(disc)
    slack = ndimage.binary_dilation(disc)
    for shift in (0, -20):  # -20: the disc across the left and right edges
        moved = [np.roll(a, shift, axis=1) for a in (image, plate, lost, slack)]
        for mask in moved[2:]:
            cropped = refined_outline(moved[0], moved[1], mask, params)
            whole = _refined(moved[0], moved[1], mask, params, 1.0)
            assert np.array_equal(cropped, whole)
            assert (cropped != mask).any()
