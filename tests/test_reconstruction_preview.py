"""The live preview's quick path (``reconstruction/preview.py``): its one-pass foreground
decision gives the silhouette module's, and its coarse-to-fine hull recovers a known body."""

from __future__ import annotations

import numpy as np
import pytest

from stc_service.jobs.capture_io import camera_calibs, volume_box
from stc_service.reconstruction.preview import (
    PreviewParams,
    PreviewRig,
    foreground_mask,
    foreground_mask_near_person,
    person_box_step,
)
from stc_service.reconstruction.silhouette import SilhouetteParams, foreground_score
from tests.rigs import small_sim_rig

THRESHOLD = 14.0


def _plate_and_frame(seed: int, grey: bool) -> tuple[np.ndarray, np.ndarray]:
    """A textured plate and a frame with a darker copy of it (shadow-like), a colour cast,
    noise, and a patch of unrelated colour (a person)."""
    rng = np.random.default_rng(seed)
    plate = rng.integers(20, 236, size=(64, 96, 3)).astype(np.float64)
    frame = plate + rng.normal(0.0, 6.0, plate.shape)
    frame[:, :32] *= rng.uniform(0.4, 1.0, size=(64, 32, 1))  # darker: shadow or not
    frame[:, 32:48] *= rng.uniform(0.9, 1.1, size=(1, 1, 3))  # a colour cast
    frame[20:40, 60:80] = rng.integers(0, 256, size=(20, 20, 3))  # someone
    plate8, frame8 = (np.clip(a, 0, 255).astype(np.uint8) for a in (plate, frame))
    if grey:
        return plate8[..., 0], frame8[..., 0]
    return plate8, frame8


@pytest.mark.parametrize("grey", [False, True])
@pytest.mark.parametrize("seed", [0, 1])
def test_foreground_mask_is_the_silhouette_score_above_the_threshold(seed: int, grey: bool) -> None:
    plate, frame = _plate_and_frame(seed, grey)
    score = foreground_score(frame, plate, SilhouetteParams(blur_sigma_px=0.0))
    mask = foreground_mask(frame, plate, THRESHOLD)
    decided = np.abs(score - THRESHOLD) > 1e-3  # float32 rounding at the threshold itself
    assert 0.05 < (score > THRESHOLD).mean() < 0.95  # both answers occur
    assert np.array_equal(mask[decided], (score > THRESHOLD)[decided])


@pytest.mark.parametrize(("seed", "width"), [(0, 512), (1, 512), (2, 256)])
def test_the_mask_near_the_person_is_the_whole_images_mask(seed: int, width: int) -> None:
    """A body and a limb as thin as the coarse grid's step (4 px at 512, 2 at 256), in a
    noisy plate: the mask computed only around what the coarse grid sees is the whole
    image's, pixel for pixel (an empty view stays empty)."""
    rng = np.random.default_rng(seed)
    height = width * 17 // 32
    thickness = person_box_step(width)
    plate = rng.integers(60, 200, size=(height, width, 3)).astype(np.uint8)
    frame = np.clip(plate + rng.normal(0.0, 2.0, plate.shape), 0, 255).astype(np.uint8)
    assert not foreground_mask_near_person(frame, plate, THRESHOLD).any()
    top, left = int(rng.integers(10, height // 2)), int(rng.integers(20, width // 2))
    frame[top : top + height // 3, left : left + width // 12] = rng.integers(0, 256, size=3)
    row = top + int(rng.integers(5, 30))
    limb = (slice(row, row + thickness), slice(left + width // 12, left + width // 3))
    frame[limb] = 255 - plate[limb]
    full = foreground_mask(frame, plate, THRESHOLD)
    near = foreground_mask_near_person(frame, plate, THRESHOLD)
    assert full[limb][:, -10:].all()  # the limb's far end is seen
    assert np.array_equal(near, full)


def test_foreground_mask_refuses_plates_of_another_size() -> None:
    plate, frame = _plate_and_frame(0, grey=False)
    with pytest.raises(ValueError, match="differ in size"):
        foreground_mask(frame, plate[:-1], THRESHOLD)


def _ball_masks(
    preview: PreviewRig, centre: np.ndarray, radius: float, seed: int
) -> dict[str, np.ndarray]:
    """Each view's silhouette of a solid ball (400 000 points inside it, projected)."""
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(400_000, 3))
    points *= (
        radius
        * rng.uniform(0, 1, (len(points), 1)) ** (1 / 3)
        / np.linalg.norm(points, axis=1, keepdims=True)
    )
    points += centre
    masks = {}
    for cam in preview.cameras:
        uv = cam.project(points).uv
        mask = np.zeros(cam.shape, dtype=bool)
        column, line = np.floor(uv[:, 0] + 0.5).astype(int), np.floor(uv[:, 1] + 0.5).astype(int)
        inside = (column >= 0) & (line >= 0) & (column < cam.width) & (line < cam.height)
        mask[line[inside], column[inside]] = True
        masks[cam.id] = mask
    return masks


def test_quick_hull_recovers_a_ball_seen_by_the_rig() -> None:
    """Silhouettes of a 25 cm ball (projected points, every view) -> the 2 cm hull holds the
    ball and nothing 8 cm beyond it (a visual hull of a convex body from 25 views)."""
    rig = small_sim_rig(n_cameras=25, scale=0.125)
    volume = volume_box(rig)
    preview = PreviewRig(camera_calibs(rig), volume, PreviewParams())
    centre = 0.5 * (np.asarray(volume.lo) + np.asarray(volume.hi))
    centre[2] = 1.0
    radius = 0.25
    occupied = preview.occupancy(_ball_masks(preview, centre, radius, seed=7))

    size = preview.params.voxel_size
    axes = [preview.lo[a] + (np.arange(occupied.shape[a]) + 0.5) * size for a in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    distance = np.linalg.norm(grid - centre, axis=-1)
    assert occupied[distance < radius - size].all()  # the ball is kept
    # a visual hull exceeds a ball where no view looks along it, and every silhouette is
    # grown by a pixel (~1.5 cm at 1/8 scale): a few cm, never a whole cell layer more
    assert not occupied[distance > radius + 0.08].any()
    volume_ratio = occupied.sum() * size**3 / (4 / 3 * np.pi * radius**3)
    assert 1.0 <= volume_ratio < 1.8, volume_ratio


def test_the_hull_is_the_same_whichever_views_are_tested_first() -> None:
    """The hull drops a cell as soon as it has missed more silhouettes than allowed: testing
    the views one, seven or all at once gives the same cells, with views missing parts."""
    rig = small_sim_rig(n_cameras=25, scale=0.125)
    volume = volume_box(rig)
    preview = PreviewRig(camera_calibs(rig), volume, PreviewParams(max_missed_views=2))
    centre = 0.5 * (np.asarray(volume.lo) + np.asarray(volume.hi))
    rng = np.random.default_rng(3)
    masks: dict[str, np.ndarray] = {}
    for offset, radius, seed in (((0.2, 0, 1.0), 0.2, 1), ((-0.25, 0.1, 0.6), 0.12, 2)):
        for camera_id, mask in _ball_masks(preview, centre + offset, radius, seed).items():
            masks[camera_id] = masks.get(camera_id, mask) | mask
    for camera_id in list(masks)[::4]:  # some views miss a stripe of both balls
        column = int(rng.integers(60, 190))
        masks[camera_id][:, column : column + 12] = False
    del masks[next(iter(masks))]  # and one camera gave no image
    hulls = [preview.occupancy(masks, view_batch=n) for n in (1, 7, len(masks))]
    assert hulls[0].sum() > 1000  # both balls are there
    assert all(np.array_equal(hulls[0], hull) for hull in hulls[1:])
