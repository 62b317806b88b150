"""Procedural textures of the simulated studio: the person's clothes and skin, floor, backdrop.

Everything is a pure function of 3D texture coordinates (metres), so a texture evaluated at
a body's rest-pose coordinates moves with the surface when the body moves. The pattern is
fine-grained (a few centimetres) so that photo-consistency has something to lock on to.

Colours are linear reflectances in [0, 1]; the renderer multiplies them by irradiance.
"""

from __future__ import annotations

import enum
import functools
from dataclasses import dataclass

import numpy as np

RGB = tuple[float, float, float]

_LATTICE = 64
"""Period of the value-noise lattice, in cells (the pattern repeats after 64 cells)."""


class Material(enum.IntEnum):
    """Per-vertex material codes of the simulated body (``PosedBody.material``)."""

    SKIN = 0
    SHIRT = 1
    TROUSERS = 2
    SHOES = 3
    HAIR = 4


def _padded_lattice(seed: int) -> np.ndarray:
    """Random lattice values, periodic, padded by one cell: (65 * 65 * 65,) float32."""
    rng = np.random.default_rng(seed)
    base = rng.random((_LATTICE,) * 3, dtype=np.float32)
    return np.pad(base, ((0, 1), (0, 1), (0, 1)), mode="wrap").ravel()


class ValueNoise:
    """Smooth 3D value noise in [0, 1]: random values on a cubic lattice, C1 interpolation.

    A fixed periodic lattice table (64^3) is looked up instead of hashing every corner,
    which is several times faster in numpy.
    """

    def __init__(self, seed: int = 0) -> None:
        self._table = _padded_lattice(seed)

    def __call__(self, points: np.ndarray, cell: float, offset: float = 0.0) -> np.ndarray:
        """Noise at ``points``.

        points : (N, 3) float, metres
        cell : float, >0, lattice spacing in metres (the feature size of the pattern)
        offset : float, shifts the lattice so that octaves of one table are uncorrelated
        returns : (N,) float32 in [0, 1]
        """
        # coordinate rows (3, N) keep every array below contiguous
        p = np.asarray(points, dtype=np.float32).T * np.float32(1.0 / cell) + np.float32(offset)
        base = np.floor(p)
        frac = p - base
        wx, wy, wz = frac * frac * (3.0 - 2.0 * frac)  # smoothstep: continuous derivative
        ix, iy, iz = base.astype(np.int32) & (_LATTICE - 1)  # two's complement: mod 64
        stride = _LATTICE + 1
        index = (ix * stride + iy) * stride + iz
        t = self._table
        dx, dy = stride * stride, stride

        def lerp(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
            return a + w * (b - a)

        # trilinear in the smoothstep weights: along z, then y, then x
        x0 = lerp(lerp(t[index], t[index + 1], wz), lerp(t[index + dy], t[index + dy + 1], wz), wy)
        i1 = index + dx
        x1 = lerp(lerp(t[i1], t[i1 + 1], wz), lerp(t[i1 + dy], t[i1 + dy + 1], wz), wy)
        return lerp(x0, x1, wx)

    def octaves(self, points: np.ndarray, cells: tuple[float, ...]) -> np.ndarray:
        """Sum of octaves with amplitude proportional to cell size, in [0, 1]: (N,) float32."""
        total = np.zeros(len(points), dtype=np.float32)
        weight_sum = 0.0
        for k, cell in enumerate(cells):
            total += np.float32(cell) * self(points, cell, offset=17.31 * (k + 1))
            weight_sum += cell
        return total / np.float32(weight_sum)


@dataclass(frozen=True)
class MaterialLook:
    """How one material looks: a colour pair mixed by a coarse field, times a fine pattern."""

    primary: RGB
    secondary: RGB
    contrast: float = 0.5
    """Fine-pattern brightness swing: albedo x (1 +- contrast / 2)."""


DEFAULT_LOOKS: tuple[MaterialLook, ...] = (
    MaterialLook((0.80, 0.56, 0.44), (0.70, 0.47, 0.38), contrast=0.25),  # skin
    MaterialLook((0.78, 0.20, 0.14), (0.92, 0.55, 0.16), contrast=0.55),  # shirt: red/orange
    MaterialLook((0.12, 0.18, 0.42), (0.10, 0.38, 0.40), contrast=0.55),  # trousers: navy/teal
    MaterialLook((0.10, 0.09, 0.08), (0.30, 0.28, 0.26), contrast=0.5),  # shoes
    MaterialLook((0.22, 0.14, 0.08), (0.35, 0.24, 0.14), contrast=0.5),  # hair
)


@dataclass(frozen=True)
class PersonTexture:
    """Clothes and skin of the simulated actor, as a function of texture coordinates.

    looks : one entry per material code (index = ``Material`` value)
    mix_cell : feature size (m) of the field that mixes a material's two colours
    pattern_cells : octave sizes (m) of the fine brightness pattern
    """

    looks: tuple[MaterialLook, ...] = DEFAULT_LOOKS
    mix_cell: float = 0.09
    pattern_cells: tuple[float, ...] = (0.035, 0.014)
    seed: int = 7

    def albedo(self, texcoords: np.ndarray, material: np.ndarray) -> np.ndarray:
        """Reflectance at surface points.

        texcoords : (N, 3) float, rest-pose coordinates (m) of the points
        material : (N,) int, material codes, < len(looks)
        returns : (N, 3) float32 in [0, 1]
        """
        noise = _noise(self.seed)
        primary = np.array([look.primary for look in self.looks], dtype=np.float32)
        secondary = np.array([look.secondary for look in self.looks], dtype=np.float32)
        contrast = np.array([look.contrast for look in self.looks], dtype=np.float32)
        material = np.asarray(material, dtype=np.intp)
        # a sharpened coarse field gives patches of either colour rather than a uniform blend
        mix = np.clip((noise(texcoords, self.mix_cell, offset=3.7) - 0.5) * 3.0 + 0.5, 0.0, 1.0)
        colour = primary[material] + mix[:, None] * (secondary[material] - primary[material])
        fine = noise.octaves(texcoords, self.pattern_cells)
        brightness = 1.0 + contrast[material] * (2.0 * fine - 1.0)
        return np.clip(colour * brightness[:, None], 0.0, 1.0)


@dataclass(frozen=True)
class StudioTexture:
    """Floor tiles, a mottled grey-blue backdrop and a dark ceiling."""

    tile_size: float = 0.5
    grout_width: float = 0.015
    tile_colour: RGB = (0.62, 0.60, 0.56)
    grout_colour: RGB = (0.30, 0.29, 0.28)
    tile_jitter: float = 0.08
    """Relative brightness spread between tiles."""
    backdrop_dark: RGB = (0.26, 0.32, 0.40)
    backdrop_light: RGB = (0.44, 0.50, 0.58)
    ceiling_colour: RGB = (0.40, 0.40, 0.42)
    seed: int = 11

    def floor(self, points: np.ndarray) -> np.ndarray:
        """Floor reflectance: points (N, 3) float on z = 0 -> (N, 3) float32."""
        noise = _noise(self.seed)
        xy = np.asarray(points, dtype=np.float32)[:, :2] / np.float32(self.tile_size)
        tile = np.floor(xy)
        inside = xy - tile
        half_grout = self.grout_width / (2.0 * self.tile_size)
        on_grout = np.any((inside < half_grout) | (inside > 1.0 - half_grout), axis=1)
        # one lattice sample per tile (cell 1 at the tile's integer coordinates, z = 0)
        tile_points = np.column_stack([tile, np.zeros(len(tile), dtype=np.float32)])
        per_tile = noise(tile_points, 1.0)
        speckle = noise.octaves(points, (0.06, 0.02))
        brightness = 1.0 + self.tile_jitter * (2.0 * per_tile - 1.0) + 0.10 * (speckle - 0.5)
        colour = np.asarray(self.tile_colour, dtype=np.float32) * brightness[:, None]
        colour[on_grout] = np.asarray(self.grout_colour, dtype=np.float32)
        return np.clip(colour, 0.0, 1.0)

    def backdrop(self, points: np.ndarray) -> np.ndarray:
        """Wall reflectance: points (N, 3) float on the backdrop -> (N, 3) float32."""
        noise = _noise(self.seed + 1)
        mottle = noise.octaves(points, (0.6, 0.25, 0.08))
        mix = np.clip((mottle - 0.5) * 2.0 + 0.5, 0.0, 1.0)[:, None]
        dark = np.asarray(self.backdrop_dark, dtype=np.float32)
        light = np.asarray(self.backdrop_light, dtype=np.float32)
        return dark + mix * (light - dark)

    def ceiling(self, points: np.ndarray) -> np.ndarray:
        """Ceiling reflectance: points (N, 3) float -> (N, 3) float32."""
        noise = _noise(self.seed + 2)
        shade = 0.9 + 0.2 * noise(points, 0.4)
        return np.asarray(self.ceiling_colour, dtype=np.float32) * shade[:, None]


@functools.lru_cache(maxsize=16)
def _noise(seed: int) -> ValueNoise:
    """One lattice table per seed, built on first use (a pure function of the seed)."""
    return ValueNoise(seed)
