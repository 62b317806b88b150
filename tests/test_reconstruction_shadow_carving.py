"""Carving with the key light's shadow (``shadow_carving.py``): a drawn body and its shadow
on the floor grid, the light's direction recovered from them, and the slack beside the body
that the lit floor rules out carved while the body stays."""

from __future__ import annotations

import numpy as np
import pytest

from stc_service.reconstruction.shadow import FloorShadow
from stc_service.reconstruction.shadow_carving import (
    ShadowCarvingParams,
    in_the_light,
    light_direction,
    shadow_cells_of,
)

CELL = 0.02


def _towards(azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    az, el = np.radians(azimuth_deg), np.radians(elevation_deg)
    return np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


def _box(lo: tuple[float, float, float], hi: tuple[float, float, float]) -> np.ndarray:
    axes = [np.arange(a + CELL / 2, b, CELL) for a, b in zip(lo, hi, strict=True)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def _floor_with_shadow_of(points: np.ndarray, direction: np.ndarray) -> FloorShadow:
    """A 6 x 6 m floor grid with the cells the points' shadows fall on (closed by a cell,
    as the vote closes them)."""
    from scipy import ndimage

    n = int(6.0 / CELL)
    grid = FloorShadow(
        corner=np.array([-3.0, -3.0]),
        cell=CELL,
        shadow=np.zeros((n, n), bool),
        ratio=np.ones((n, n), np.float32),
    )
    cells, on = shadow_cells_of(points, direction, grid)
    shadow = np.zeros((n, n), bool)
    shadow[cells[on, 0], cells[on, 1]] = True
    shadow = ndimage.binary_closing(shadow, iterations=1) | shadow
    return FloorShadow(grid.corner, CELL, shadow, np.where(shadow, 0.7, 1.0).astype(np.float32))


@pytest.mark.parametrize(("azimuth", "elevation"), [(-40.0, 50.0), (140.0, 35.0), (75.0, 62.0)])
def test_the_lights_direction_is_found_from_the_bodys_shadow(
    azimuth: float, elevation: float
) -> None:
    """A standing body (trunk, legs apart, one arm raised) casts its shadow along a known
    direction; the searched direction's shadow overlaps it most, within the grid step."""
    body = np.concatenate(
        [
            _box((-0.15, -0.1, 0.9), (0.15, 0.1, 1.5)),  # trunk
            _box((-0.15, -0.06, 0.0), (-0.03, 0.06, 0.9)),  # legs
            _box((0.03, -0.06, 0.0), (0.15, 0.06, 0.9)),
            _box((0.15, -0.04, 1.3), (0.23, 0.04, 2.0)),  # raised arm
            _box((-0.09, -0.09, 1.5), (0.09, 0.09, 1.72)),  # head
        ]
    )
    truth = _towards(azimuth, elevation)
    floor = _floor_with_shadow_of(body, truth)
    found, overlap = light_direction(body, floor, ShadowCarvingParams())
    angle = np.degrees(np.arccos(np.clip(found @ truth, -1.0, 1.0)))
    assert angle < 4.0
    assert overlap > 0.6


def test_slack_on_the_lit_floors_path_is_carved_and_the_body_stays() -> None:
    """The hull of a suit the views cannot tell from the backdrop: the body plus a slab of
    slack beside it, across the light's rays. The floor shows only the body's shadow, so
    the slab's shadow falls on lit cells: it is carved, every body point stays (also the
    raised arm, whose shadow is two cells wide), and slack along the rays (behind the body
    as the light sees it) stays too: one light cannot rule it out."""
    towards = _towards(-40.0, 50.0)
    body = np.concatenate(
        [
            _box((-0.15, -0.1, 0.0), (0.15, 0.1, 1.5)),
            _box((0.15, -0.02, 1.3), (0.19, 0.02, 2.0)),  # a thin raised arm
        ]
    )
    floor = _floor_with_shadow_of(body, towards)
    lit = ~floor.shadow
    across = np.cross(towards, [0.0, 0.0, 1.0])
    across /= np.linalg.norm(across)
    slab = _box((-0.15, -0.1, 0.6), (0.15, 0.1, 1.2)) + 0.35 * across  # beside the body
    hidden = _box((-0.1, -0.05, 0.6), (0.1, 0.05, 1.0)) - 0.3 * np.r_[towards[:2], 0.0]
    # 'hidden' stands on the far side of the body from the light: its shadow falls in
    # the body's own
    hidden = hidden[~in_the_light(hidden, towards, lit, floor, 0)]
    assert len(hidden) > 100
    carved = in_the_light(np.concatenate([body, slab, hidden]), towards, lit, floor, 1)
    n_body, n_slab = len(body), len(slab)
    assert not carved[:n_body].any()
    assert carved[n_body : n_body + n_slab].mean() > 0.9
    assert not carved[n_body + n_slab :].any()
