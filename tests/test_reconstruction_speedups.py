"""The fast path's rewritten kernels against the computations they replace, value for value:
the colour models' channel sums, the foreground score with the chroma only where a shadow
may be, the broken-transfer check in uint8, the body's projection on a window, the
watertight check from one sort, and the thread pool's order and errors."""

from __future__ import annotations

import numpy as np
import pytest

from stc_service.reconstruction.coarse_to_fine import sampled_garbled_fraction
from stc_service.reconstruction.hull import (
    HullParams,
    SilhouetteView,
    VolumeBox,
    hull_values,
    visual_hull,
)
from stc_service.reconstruction.mesh import is_watertight
from stc_service.reconstruction.parallel import chunk_bounds, map_ordered
from stc_service.reconstruction.shadow import FloorShadowParams, body_in_view
from stc_service.reconstruction.silhouette import (
    SilhouetteParams,
    as_rgb_float,
    channel_dot,
    foreground_score,
    signed_distance,
)
from tests.test_reconstruction_fast import _cameras, _points, _sphere_mask


def _reference_score(
    image: np.ndarray, plate: np.ndarray, params: SilhouetteParams, allowed: np.ndarray | None
) -> np.ndarray:
    """The score as it was first written: einsum sums, chroma and distance everywhere."""
    import cv2

    img = cv2.GaussianBlur(as_rgb_float(image), (0, 0), params.blur_sigma_px)
    bg = cv2.GaussianBlur(as_rgb_float(plate), (0, 0), params.blur_sigma_px)
    ratio = np.einsum("ijc,ijc->ij", img, bg) / np.maximum(np.einsum("ijc,ijc->ij", bg, bg), 1.0)
    diff = img - bg
    full = np.sqrt(np.einsum("ijc,ijc->ij", diff, diff))
    chroma_vec = img - ratio[:, :, None] * bg
    chroma = np.sqrt(np.einsum("ijc,ijc->ij", chroma_vec, chroma_vec))
    if allowed is None:
        shadow_like = (ratio >= params.shadow_min_ratio) & (ratio < 1.0)
    else:
        shadow_like = allowed & (ratio < 1.0)
    return np.where(shadow_like, chroma, full).astype(np.float32)


def _frame(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A plate and a frame with a darker band (a shadow), a person-like block and noise."""
    plate = rng.integers(40, 220, size=(90, 130, 3), dtype=np.uint8)
    frame = plate.astype(np.float64) + rng.normal(0, 2, plate.shape)
    frame[60:80] *= 0.6
    frame[10:50, 40:70] = (200, 40, 30)
    return plate, np.clip(frame, 0, 255).astype(np.uint8)


def test_the_channel_sums_are_numpys_bit_for_bit() -> None:
    rng = np.random.default_rng(10)
    a, b = (rng.uniform(0, 255, (300, 200, 3)).astype(np.float32) for _ in range(2))
    assert np.array_equal(channel_dot(a, b), np.sum(a * b, axis=-1))
    assert np.array_equal(np.sqrt(channel_dot(a - b, a - b)), np.linalg.norm(a - b, axis=-1))


@pytest.mark.parametrize("shadow", ["none", "sparse", "everywhere"])
def test_the_foreground_score_is_the_reference_score(shadow: str) -> None:
    rng = np.random.default_rng(11)
    plate, image = _frame(rng)
    allowed = {
        "none": None,  # ratio-based: about half of the plate's pixels are shadow-like
        "sparse": np.zeros(plate.shape[:2], bool),
        "everywhere": np.ones(plate.shape[:2], bool),
    }[shadow]
    if shadow == "sparse":
        allowed[62:70, 10:60] = True
    params = SilhouetteParams()
    expected = _reference_score(image, plate, params, allowed)
    got = foreground_score(image, plate, params, allowed)
    assert got.dtype == np.float32 and np.array_equal(got, expected)
    assert (got > params.high_threshold).sum() > 500  # the block stands out


def _reference_garbled(image: np.ndarray, row_step: int, step: int = 96) -> float:
    px = np.asarray(image)
    if px.ndim == 2:
        px = px[..., None]
    top = px[0 : px.shape[0] - 1 : row_step].astype(np.int16)
    below = px[1 : px.shape[0] : row_step].astype(np.int16)[: len(top)]
    top = top[: len(below)]
    right = np.abs(np.diff(top, axis=1)).max(axis=2)
    down = np.abs(below - top)[:, :-1].max(axis=2)
    return float(np.mean((right > step) & (down > step)))


@pytest.mark.parametrize("shape", [(241, 320, 3), (240, 321), (9, 16, 3)])
def test_the_uint8_transfer_check_is_the_int16_one(shape: tuple[int, ...]) -> None:
    rng = np.random.default_rng(12)
    noise = rng.integers(0, 256, size=shape, dtype=np.uint8)
    picture = np.zeros(shape, np.uint8)
    picture[2:7, 3:12] = 250  # sharp corners
    for image in (noise, picture):
        for row_step in (1, 8):
            assert sampled_garbled_fraction(image, row_step) == _reference_garbled(image, row_step)
    assert sampled_garbled_fraction(noise, 8) > 0.15  # mono noise: one channel to jump


def test_the_body_on_a_window_is_the_whole_views_body_there() -> None:
    cameras = _cameras(12)
    views = [SilhouetteView(c, signed_distance(_sphere_mask(c))) for c in cameras]
    hull = visual_hull(views, VolumeBox(), HullParams(voxel_size=0.02, levels=3))
    params = FloorShadowParams(body_erode_px=2)
    windows = [
        (slice(30, 80), slice(40, 110)),  # across the body's edge
        (slice(0, 25), slice(0, 160)),  # on the image border
        (slice(100, 120), slice(140, 160)),  # far from it
    ]
    for cam in cameras[:4]:
        whole = body_in_view(hull, cam, params)
        assert whole.any()
        for window in windows:
            assert np.array_equal(body_in_view(hull, cam, params, window), whole[window])


def test_the_watertight_check_from_one_sort_agrees_with_unique_and_isin() -> None:
    def reference(faces: np.ndarray) -> bool:
        directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
        n = int(faces.max()) + 1
        key = directed[:, 0].astype(np.int64) * n + directed[:, 1]
        reverse = directed[:, 1].astype(np.int64) * n + directed[:, 0]
        unique_key, counts = np.unique(key, return_counts=True)
        return bool((counts == 1).all() and np.isin(reverse, unique_key).all())

    tetra = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])
    cases = {
        "closed": tetra,
        "open": tetra[:-1],
        "doubled": np.concatenate([tetra, tetra[:1]]),
        "flipped": np.concatenate([tetra[:-1], tetra[-1:, ::-1]]),
        "two sheets": np.array([[0, 1, 2], [0, 2, 1]]),
    }
    got = {name: is_watertight(faces) for name, faces in cases.items()}
    assert got == {name: reference(faces) for name, faces in cases.items()}
    assert got["closed"] and got["two sheets"] and not got["open"] and not got["flipped"]


def test_the_thread_pool_keeps_the_order_and_raises_the_first_error() -> None:
    assert map_ordered(lambda x: x * x, list(range(20)), threads=3) == [x * x for x in range(20)]

    def fails_on_odd(x: int) -> int:
        if x % 2:
            raise ValueError(f"odd {x}")
        return x

    with pytest.raises(ValueError, match="odd 1"):
        map_ordered(fails_on_odd, list(range(8)), threads=2)
    assert chunk_bounds(10, 4, threads=1) == [(0, 4), (4, 8), (8, 10)]
    assert chunk_bounds(10, 100, threads=2) == [(0, 5), (5, 10)]
    assert chunk_bounds(0, 4, threads=2) == []


def test_the_hull_field_on_three_threads_is_the_serial_field() -> None:
    cameras = _cameras(12)
    views = [SilhouetteView(c, signed_distance(_sphere_mask(c))) for c in cameras]
    points = _points(9000, seed=13)
    for k in (1, 3):
        serial = hull_values(points, views, k, 4)
        assert np.array_equal(hull_values(points, views, k, 4, threads=3), serial)
        assert (serial > 0).sum() > 100
