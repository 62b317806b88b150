"""Silhouettes scored against the simulator's true masks, and a drawn test scene, for the
appearance tests."""

from __future__ import annotations

import numpy as np


def median_missing_extra(
    masks: dict[str, np.ndarray], truth: dict[str, np.ndarray]
) -> tuple[float, float]:
    """The median view's missing and extra pixels, as fractions of its true person pixels.

    masks, truth : camera id -> (H, W) bool (every camera of ``truth`` in ``masks``)
    """
    missing = [float((t & ~masks[c]).sum() / t.sum()) for c, t in truth.items()]
    extra = [float((masks[c] & ~t).sum() / t.sum()) for c, t in truth.items()]
    return float(np.median(missing)), float(np.median(extra))


SCENE_SIZE = 64


def drawn_person(
    seed: int, person_rgb: tuple[int, int, int], *, with_arm: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A textured plate with camera noise, a disc (radius 12 px) of the person's colour and,
    ``with_arm``, a vertical 'arm' one pixel wide beside it.

    returns : image, plate (SCENE_SIZE, SCENE_SIZE, 3) uint8; disc, arm (SCENE_SIZE,
        SCENE_SIZE) bool (arm all False without it)
    """
    size = SCENE_SIZE
    rng = np.random.default_rng(seed)
    plate = np.clip(
        rng.normal(110.0, 12.0, (size, size, 3)).round() + np.arange(size)[:, None, None] * 0.5,
        0,
        255,
    )
    rows, cols = np.mgrid[:size, :size]
    disc = (rows - 32) ** 2 + (cols - 26) ** 2 <= 12**2
    arm = (cols == 50) & (rows > 10) & (rows < 54) & with_arm
    image = plate.copy()
    image[disc | arm] = person_rgb
    image = np.clip(image + rng.normal(0.0, 2.0, image.shape), 0, 255)
    return image.astype(np.uint8), plate.astype(np.uint8), disc, arm
