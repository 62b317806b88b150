"""Silhouettes: a synthetic studio with a known person mask, sensor noise, a soft floor
shadow, a low-contrast limb, one-pixel gaps and thin parts."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stc_service.reconstruction.silhouette import (
    SilhouetteError,
    SilhouetteParams,
    foreground_score,
    signed_distance,
    silhouette,
)

H, W = 200, 160


def _studio(rng: np.random.Generator) -> np.ndarray:
    """A mottled grey-blue backdrop, (H, W, 3) float."""
    mottle = cv2.GaussianBlur(rng.random((H, W)).astype(np.float32), (0, 0), 6.0)
    mottle = (mottle - mottle.min()) / (mottle.max() - mottle.min())
    dark, light = np.array([66.0, 82.0, 102.0]), np.array([112.0, 128.0, 148.0])
    return dark + mottle[:, :, None] * (light - dark)


def _expose(linear: np.ndarray, rng: np.random.Generator, sigma: float = 2.0) -> np.ndarray:
    noisy = linear + rng.normal(0.0, sigma, linear.shape)
    return np.clip(noisy + 0.5, 0, 255).astype(np.uint8)


def _scene(rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Clean plate, frame and masks of a person with awkward parts."""
    plate = _studio(rng)
    frame = plate.copy()
    person = np.zeros((H, W), bool)
    person[30:170, 60:100] = True  # trunk and legs
    texture = 0.8 + 0.4 * cv2.GaussianBlur(rng.random((H, W)).astype(np.float32), (0, 0), 2)
    frame[person] = (np.array([200.0, 60.0, 40.0]) * texture[:, :, None])[person]
    # an arm beside the trunk with a one-pixel gap
    arm = np.zeros((H, W), bool)
    arm[40:140, 102:108] = True
    frame[arm] = [190.0, 140.0, 110.0]
    gap = np.zeros((H, W), bool)
    gap[40:140, 101] = True
    # a finger one pixel wide at the end of the arm, strong contrast
    finger = np.zeros((H, W), bool)
    finger[140:152, 105] = True
    frame[finger] = [220.0, 170.0, 140.0]
    # a low-contrast forearm (navy on the grey-blue backdrop) hanging off the trunk
    low = np.zeros((H, W), bool)
    low[60:66, 20:60] = True
    frame[low] = plate[low] * 0.8 + np.array([-12.0, -8.0, 22.0])
    # a hole between an arm on the hip and the trunk: real background, 6 x 10 pixels
    hole = np.zeros((H, W), bool)
    hole[100:110, 70:76] = True
    frame[hole] = plate[hole]
    # a soft shadow on the floor beside the feet: the plate darkened, chroma kept
    shadow = np.zeros((H, W), bool)
    shadow[165:195, 100:150] = True
    ramp = np.linspace(0.62, 0.95, 50)[None, :, None]
    frame[165:195, 100:150] = plate[165:195, 100:150] * ramp
    truth = (person | arm | finger | low) & ~hole
    return {
        "plate": _expose(plate, rng),
        "frame": _expose(frame, rng),
        "truth": truth,
        "gap": gap,
        "finger": finger,
        "low": low,
        "hole": hole,
        "shadow": shadow,
    }


@pytest.fixture(scope="module")
def scene() -> dict[str, np.ndarray]:
    return _scene(np.random.default_rng(11))


def test_silhouette_matches_the_truth(scene: dict[str, np.ndarray]) -> None:
    mask = silhouette(scene["frame"], scene["plate"])
    truth = scene["truth"]
    wrong = int((mask != truth).sum())
    assert wrong / truth.sum() < 0.005, wrong


def test_soft_floor_shadow_is_background(scene: dict[str, np.ndarray]) -> None:
    mask = silhouette(scene["frame"], scene["plate"])
    assert mask[scene["shadow"]].mean() < 0.005


def test_one_pixel_gap_stays_open(scene: dict[str, np.ndarray]) -> None:
    """A blurred decision bridges the gap (and webs the hull); the sharp one does not."""
    mask = silhouette(scene["frame"], scene["plate"])
    assert mask[scene["gap"]].mean() < 0.02
    blurred_only = (
        foreground_score(scene["frame"], scene["plate"]) > SilhouetteParams().low_threshold
    )
    assert blurred_only[scene["gap"]].mean() > 0.9  # the trap this guards against is real


def test_thin_and_low_contrast_parts_are_kept(scene: dict[str, np.ndarray]) -> None:
    mask = silhouette(scene["frame"], scene["plate"])
    assert mask[scene["finger"]].mean() > 0.9
    assert mask[scene["low"]].mean() > 0.95


def test_real_holes_are_kept_and_pinholes_filled(scene: dict[str, np.ndarray]) -> None:
    frame = scene["frame"].copy()
    frame[80, 80] = scene["plate"][80, 80]  # one pixel exactly like the background
    frame[81, 80] = scene["plate"][81, 80]
    mask = silhouette(frame, scene["plate"])
    assert mask[80, 80] and mask[81, 80]
    assert mask[scene["hole"]].mean() < 0.05


def test_noise_alone_gives_no_silhouette() -> None:
    rng = np.random.default_rng(3)
    plate = _studio(rng)
    mask = silhouette(_expose(plate, rng), _expose(plate, rng))
    assert mask.sum() == 0


def test_mono_images_are_accepted() -> None:
    """Mono has no chroma to tell a shadow from a darker garment: with the shadow model
    switched off (shadow_min_ratio=1) a person darker than the plate is found."""
    rng = np.random.default_rng(8)
    plate = _studio(rng).mean(axis=2) + 20.0
    frame = plate.copy()
    frame[40:160, 60:100] = 70.0
    truth = np.zeros((H, W), bool)
    truth[40:160, 60:100] = True
    grey_frame, grey_plate = _expose(frame, rng), _expose(plate, rng)
    assert silhouette(grey_frame, grey_plate)[truth].mean() < 0.5  # read as a shadow
    mask = silhouette(grey_frame, grey_plate, SilhouetteParams(shadow_min_ratio=1.0))
    assert (mask != truth).sum() / truth.sum() < 0.005


def test_signed_distance_outline_is_half_way_between_pixels() -> None:
    mask = np.zeros((20, 20), bool)
    mask[5:15, 5:15] = True
    sd = signed_distance(mask)
    assert sd[10, 5] == pytest.approx(0.5)
    assert sd[10, 4] == pytest.approx(-0.5)
    assert sd[10, 10] == pytest.approx(4.5)
    assert (signed_distance(np.zeros((4, 4), bool)) < 0).all()


def test_mismatched_inputs_raise() -> None:
    with pytest.raises(SilhouetteError, match="differ in size"):
        silhouette(np.zeros((10, 10, 3), np.uint8), np.zeros((10, 12, 3), np.uint8))
    with pytest.raises(SilhouetteError, match="uint8"):
        silhouette(np.zeros((10, 10, 3), np.float32), np.zeros((10, 10, 3), np.uint8))
