"""Outline pixels grow only from what the other views vouch for (``vouched.py``): a drawn
patch of shadow one view holds does not spread; on the rendered textured backdrop the
worst view's wrong pixels fall while the outline's person pixels stay."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from drivers.config import load_rig
from drivers.sim.appearance_sweep import SweepCase, render_case
from stc_service.jobs.capture_io import camera_calibs, volume_box
from stc_service.reconstruction.outline import OutlineParams, outline_pixels, refined_outline
from stc_service.reconstruction.pipeline import ReconstructionParams, silhouettes_of
from stc_service.reconstruction.silhouette import noise_scale
from stc_service.reconstruction.vouched import VouchedParams, vouched_pixels

SIM_50 = Path(__file__).resolve().parent.parent / "rig_config" / "sim-50.yaml"
SIZE = 64


def test_a_patch_of_shadow_one_view_holds_does_not_grow() -> None:
    """A disc of the person's colour beside a shadow on a noisy plate. The silhouette has
    lost the disc's outer ring and holds the shadow's core (a view that kept a shadow).
    Anchored on the disc, the ring comes back and the shadow gains nothing; anchored on
    the whole silhouette, the shadow grows too."""
    from scipy import ndimage

    rng = np.random.default_rng(7)
    plate = np.clip(rng.normal(120.0, 10.0, (SIZE, SIZE, 3)), 0, 255)
    rows, cols = np.mgrid[:SIZE, :SIZE]
    disc = (rows - 32) ** 2 + (cols - 20) ** 2 <= 10**2
    shadow = (np.abs(rows - 32) <= 8) & (cols >= 34) & (cols <= 56)
    image = plate.copy()
    image[shadow] *= 0.55  # the plate darkened: it differs from the plate, like itself
    image[disc] = (200, 60, 40)
    image = np.clip(image + rng.normal(0.0, 2.0, image.shape), 0, 255).astype(np.uint8)
    plate = plate.astype(np.uint8)
    ring = disc & ~ndimage.binary_erosion(disc)
    held_shadow = ndimage.binary_erosion(shadow, iterations=2)
    mask = (disc & ~ring) | held_shadow

    loose = outline_pixels(image, plate, mask, OutlineParams())
    anchored = outline_pixels(image, plate, mask, OutlineParams(), anchor=disc & ~ring)
    assert (loose & shadow).sum() > 40  # the shadow's ring is added without the anchor
    assert (anchored & shadow).sum() == 0
    assert (anchored & ring).sum() == ring.sum() == (loose & ring).sum()
    # refined_outline crops around the silhouette: the same pixels with the anchor
    refined = refined_outline(image, plate, mask, OutlineParams(), anchor=disc & ~ring)
    assert np.array_equal(refined, mask | anchored)


def test_the_textured_backdrops_worst_view_no_longer_grows_into_the_wall() -> None:
    """textured / backdrop / tall-male, all 50 sim cameras at 1/8, the first attempt's
    silhouettes before the outline step. The seventh round's outline pixels (any
    silhouette pixel as the neighbour inside) add patches of the backdrop to the worst
    view (19.8 % of its person's pixels wrong, cam16 +8 %); anchored on the pixels a hull
    tolerating 40 % of the views vouches for, the worst view is back near 11 %, under
    half the wrong pixels are added, and nine in ten of the person's pixels still are."""
    rig = load_rig(SIM_50, render_scale=0.125)
    cameras = camera_calibs(rig)
    # before the outline step, and so before the boundary step after it
    params = ReconstructionParams(
        volume=volume_box(rig), refine=None, fill=None, outline=None, boundary=None
    )
    (frame,) = render_case(SweepCase("textured", "backdrop", "tall-male"), rig, [1.0])
    before, _ = silhouettes_of(frame.images, frame.plates, cameras, params, {})
    kept = [cam for cam in cameras if cam.id in before]
    anchors = vouched_pixels(before, kept, params.volume, VouchedParams())
    assert set(anchors) == set(before)
    outline = OutlineParams()
    tallies = {}
    loose_added: dict[str, np.ndarray] = {}
    for name, anchor_of in (("loose", {}), ("anchored", anchors)):
        right = wrong = 0
        worst = 0.0
        for cam_id, mask in before.items():
            image, plate = frame.images[cam_id], frame.plates[cam_id]
            scale = noise_scale(image, plate)
            added = outline_pixels(image, plate, mask, outline, scale, anchor_of.get(cam_id))
            # the anchor only restricts: every anchored addition is a loose one too
            assert not (added & ~loose_added.setdefault(cam_id, added)).any()
            truth = frame.masks[cam_id]
            right += int((added & truth).sum())
            wrong += int((added & ~truth).sum())
            worst = max(worst, float(((mask | added) ^ truth).sum() / truth.sum()))
        tallies[name] = (right, wrong, worst)
    (loose_right, loose_wrong, loose_worst) = tallies["loose"]
    (right, wrong, worst) = tallies["anchored"]
    assert loose_worst > 0.16
    assert worst < 0.13
    assert wrong < 0.5 * loose_wrong
    assert right >= 0.9 * loose_right > 50
