"""Domain randomisation of the simulated studio: backdrops, lights, cameras and clothing.

Two independent choices, each a named preset or an integer seed (a random draw):

* the **studio** (:func:`studio_look`): backdrop and floor (grey, textured, green screen,
  dark), the lights (number, direction, intensity, colour temperature, hard or soft,
  shadows on the body), and how every camera responds (gain, white balance, sensor noise,
  motion blur);
* the **clothing** (:func:`clothing_texture`): solid colours (including the backdrop's own
  hue and luminance), dark, light, saturated, mottled patterns at several scales, a
  two-piece outfit.

``"default"`` for both is the product's own look, unchanged (the renderer's defaults).
Everything is a pure function of the preset name or seed and the camera count.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drivers.sim.studio import DEFAULT_LIGHTS, DirectionalLight, Studio
from drivers.sim.texture import (
    DEFAULT_LOOKS,
    RGB,
    Material,
    MaterialLook,
    PersonTexture,
    StudioTexture,
)


class AppearanceError(ValueError):
    """An unknown preset, or a seed that is not a non-negative integer."""


@dataclass(frozen=True)
class CameraResponse:
    """How one camera turns light into grey levels (on top of the renderer's model).

    gain : overall exposure factor (auto-exposure differences between cameras), > 0
    white_balance : per-channel factors (R, G, B), > 0
    noise_sigma : Gaussian sensor noise, 8-bit grey levels, >= 0
    """

    gain: float = 1.0
    white_balance: RGB = (1.0, 1.0, 1.0)
    noise_sigma: float = 2.0

    def factors(self) -> np.ndarray:
        """gain x white balance : (3,) float32"""
        return np.float32(self.gain) * np.asarray(self.white_balance, dtype=np.float32)


@dataclass(frozen=True)
class CameraSpread:
    """How much the cameras of one studio differ from each other (drawn per camera).

    gain : (low, high) of a log-uniform gain
    white_balance : half-width of a uniform factor on R and B (G is the reference)
    noise_sigma : (low, high) of a uniform noise level, grey levels
    """

    gain: tuple[float, float] = (1.0, 1.0)
    white_balance: float = 0.0
    noise_sigma: tuple[float, float] = (2.0, 2.0)

    def draw(self, n_cameras: int, rng: np.random.Generator) -> tuple[CameraResponse, ...]:
        out = []
        for _ in range(n_cameras):
            gain = float(np.exp(rng.uniform(np.log(self.gain[0]), np.log(self.gain[1]))))
            r, b = rng.uniform(1.0 - self.white_balance, 1.0 + self.white_balance, size=2)
            noise = float(rng.uniform(*self.noise_sigma))
            out.append(CameraResponse(gain, (float(r), 1.0, float(b)), noise))
        return tuple(out)


@dataclass(frozen=True)
class StudioLook:
    """A studio preset resolved for a rig.

    name : the preset (or ``seed-N``)
    studio : backdrop, floor, lights
    responses : one per camera, in the rig's order; None = the renderer's defaults
    motion_blur : shutter time as a fraction of the frame period (0 = a sharp image)
    """

    name: str
    studio: Studio
    responses: tuple[CameraResponse, ...] | None
    motion_blur: float = 0.0

    def backdrop_albedo(self) -> np.ndarray:
        """Mean reflectance of the backdrop : (3,) float32 (the colour clothing may copy)."""
        tex = self.studio.texture
        return 0.5 * (
            np.asarray(tex.backdrop_dark, np.float32) + np.asarray(tex.backdrop_light, np.float32)
        )


def colour_temperature(kelvin: float) -> RGB:
    """Approximate linear RGB of a black body at ``kelvin``, green = 1 (2000-10000 K)."""
    table_k = np.array([2000, 2700, 3200, 4000, 5000, 5600, 6500, 8000, 10000], float)
    red = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.86, 0.78])
    blue = np.array([0.20, 0.42, 0.55, 0.72, 0.87, 0.93, 1.0, 1.12, 1.22])
    green = np.array([0.62, 0.72, 0.78, 0.86, 0.93, 0.96, 1.0, 0.95, 0.92])
    k = float(np.clip(kelvin, table_k[0], table_k[-1]))
    r, g, b = (float(np.interp(k, table_k, c)) for c in (red, green, blue))
    return (r / g, 1.0, b / g)


def _light(
    azimuth_deg: float,
    elevation_deg: float,
    intensity: float,
    kelvin: float = 6500.0,
    radius_deg: float = 3.0,
) -> DirectionalLight:
    az, el = np.radians(azimuth_deg), np.radians(elevation_deg)
    direction = (np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el))
    return DirectionalLight(direction, intensity, colour_temperature(kelvin), radius_deg)


def _backdrop(kind: str, rng: np.random.Generator | None = None) -> StudioTexture:
    """The walls and floor of one backdrop kind (``rng`` jitters the colours of a draw)."""
    jitter = 1.0 if rng is None else float(rng.uniform(0.85, 1.15))

    def tint(r: float, g: float, b: float) -> tuple[float, float, float]:
        return (r * jitter, g * jitter, b * jitter)

    if kind == "grey":
        g = 0.46 * jitter
        return StudioTexture(
            tile_colour=tint(0.50, 0.50, 0.49),
            grout_colour=tint(0.40, 0.40, 0.39),
            tile_jitter=0.03,
            backdrop_dark=(g - 0.02, g - 0.02, g - 0.02),
            backdrop_light=(g + 0.02, g + 0.02, g + 0.02),
        )
    if kind == "textured":
        return StudioTexture(
            tile_colour=(0.58, 0.52, 0.44),
            grout_colour=(0.22, 0.20, 0.18),
            tile_jitter=0.15,
            backdrop_dark=tint(0.14, 0.16, 0.20),
            backdrop_light=tint(0.62, 0.60, 0.55),
        )
    if kind == "green-screen":
        return StudioTexture(
            tile_colour=tint(0.10, 0.44, 0.14),
            grout_colour=(0.09, 0.40, 0.13),
            tile_jitter=0.03,
            backdrop_dark=tint(0.08, 0.42, 0.12),
            backdrop_light=tint(0.10, 0.48, 0.15),
        )
    if kind == "dark":
        return StudioTexture(
            tile_colour=tint(0.10, 0.10, 0.10),
            grout_colour=(0.06, 0.06, 0.06),
            tile_jitter=0.05,
            backdrop_dark=tint(0.04, 0.04, 0.05),
            backdrop_light=tint(0.07, 0.07, 0.08),
            ceiling_colour=(0.05, 0.05, 0.05),
        )
    raise AppearanceError(f"unknown backdrop {kind!r}; choose one of {', '.join(BACKDROPS)}")


BACKDROPS: tuple[str, ...] = ("grey", "textured", "green-screen", "dark")

_VARIED_CAMERAS = CameraSpread(gain=(0.8, 1.25), white_balance=0.08, noise_sigma=(1.0, 4.0))


def _studio_presets() -> dict[str, tuple[Studio, CameraSpread | None, float]]:
    return {
        "default": (Studio(), None, 0.0),
        # the studio: plain grey, soft light, cameras that differ
        "grey": (
            Studio(texture=_backdrop("grey"), lights=DEFAULT_LIGHTS),
            _VARIED_CAMERAS,
            0.0,
        ),
        "textured": (
            Studio(
                texture=_backdrop("textured"),
                lights=(
                    _light(-50, 55, 0.28, 3200),
                    _light(120, 35, 0.14, 5600),
                    _light(30, 70, 0.10, 6500),
                ),
                ambient=0.45,
            ),
            _VARIED_CAMERAS,
            0.0,
        ),
        "green-screen": (
            Studio(
                texture=_backdrop("green-screen"),
                lights=(_light(-40, 50, 0.30, 5600), _light(140, 40, 0.15, 5600)),
                ambient=0.5,
            ),
            _VARIED_CAMERAS,
            0.25,
        ),
        "dark": (
            Studio(
                texture=_backdrop("dark"),
                lights=(_light(60, 60, 0.55, 4000, radius_deg=0.0),),
                ambient=0.35,
                body_shadows=True,
            ),
            _VARIED_CAMERAS,
            0.0,
        ),
        # one hard key light low in the sky: long sharp floor shadows, shadows on the body
        "hard-light": (
            Studio(
                texture=_backdrop("grey"),
                lights=(_light(-30, 40, 0.55, 5000, radius_deg=0.0), _light(150, 60, 0.08)),
                ambient=0.30,
                body_shadows=True,
            ),
            _VARIED_CAMERAS,
            0.25,
        ),
    }


STUDIO_PRESETS: tuple[str, ...] = tuple(_studio_presets())
CLOTHING_PRESETS: tuple[str, ...] = (
    "default",
    "mottled",
    "mottled-fine",
    "mottled-coarse",
    "backdrop",
    "dark",
    "light",
    "saturated",
    "two-piece",
)


def _seed_of(spec: str, what: str, presets: tuple[str, ...]) -> int:
    try:
        seed = int(spec)
    except ValueError:
        raise AppearanceError(
            f"unknown {what} {spec!r}; choose one of {', '.join(presets)} or a seed (integer >= 0)"
        ) from None
    if seed < 0:
        raise AppearanceError(f"{what} seed must be >= 0, got {seed}")
    return seed


def check_studio(spec: str) -> str:
    """``spec`` if it names a studio preset or a seed; else :class:`AppearanceError`."""
    if spec not in STUDIO_PRESETS:
        _seed_of(spec, "studio", STUDIO_PRESETS)
    return spec


def check_clothing(spec: str) -> str:
    """``spec`` if it names a clothing preset or a seed; else :class:`AppearanceError`."""
    if spec not in CLOTHING_PRESETS:
        _seed_of(spec, "clothing", CLOTHING_PRESETS)
    return spec


def _random_studio(seed: int) -> tuple[Studio, CameraSpread, float]:
    rng = np.random.default_rng([seed, 4201])
    kind = BACKDROPS[int(rng.integers(len(BACKDROPS)))]
    hard = bool(rng.random() < 0.5)
    lights = tuple(
        _light(
            float(rng.uniform(0, 360)),
            float(rng.uniform(25, 75)),
            float(rng.uniform(0.08, 0.4)),
            float(rng.uniform(2700, 7500)),
            radius_deg=0.0 if hard and k == 0 else float(rng.uniform(1, 6)),
        )
        for k in range(int(rng.integers(1, 5)))
    )
    studio = Studio(
        texture=_backdrop(kind, rng),
        lights=lights,
        ambient=float(rng.uniform(0.25, 0.6)),
        body_shadows=bool(rng.random() < 0.5),
    )
    blur = float(rng.choice([0.0, 0.0, 0.15, 0.3]))
    return studio, _VARIED_CAMERAS, blur


def studio_look(spec: str, n_cameras: int, seed: int = 0) -> StudioLook:
    """A studio preset (``STUDIO_PRESETS``) or a random studio drawn from an integer seed.

    spec : preset name, or a decimal integer >= 0
    n_cameras : cameras of the rig (one response each)
    seed : draws the per-camera responses of a preset (a seeded studio draws its own)
    """
    presets = _studio_presets()
    if spec in presets:
        studio, spread, blur = presets[spec]
        name, rng = spec, np.random.default_rng([seed, 4202])
    else:
        draw = _seed_of(spec, "studio", STUDIO_PRESETS)
        studio, spread, blur = _random_studio(draw)
        name, rng = f"seed-{draw}", np.random.default_rng([draw, 4203])
    responses = None if spread is None else spread.draw(n_cameras, rng)
    return StudioLook(name=name, studio=studio, responses=responses, motion_blur=blur)


def _with_clothes(
    shirt: MaterialLook, trousers: MaterialLook, mix_cell: float = 0.09
) -> PersonTexture:
    looks = list(DEFAULT_LOOKS)
    looks[Material.SHIRT] = shirt
    looks[Material.TROUSERS] = trousers
    return PersonTexture(looks=tuple(looks), mix_cell=mix_cell)


def _solid(colour: RGB | np.ndarray, contrast: float = 0.1) -> MaterialLook:
    c = tuple(float(v) for v in np.clip(np.asarray(colour, float), 0.0, 1.0))
    rgb = (c[0], c[1], c[2])
    return MaterialLook(rgb, rgb, contrast=contrast)


_BLUE_GREY: RGB = (0.30, 0.34, 0.40)
_TAN: RGB = (0.62, 0.50, 0.36)


def clothing_texture(spec: str, look: StudioLook) -> PersonTexture:
    """A clothing preset (``CLOTHING_PRESETS``) or random clothes drawn from an integer seed.

    ``backdrop`` copies the studio's backdrop colour (its hue and its luminance), so it
    depends on ``look``.
    """
    mottled = MaterialLook(_BLUE_GREY, _TAN, contrast=0.3)
    if spec == "default":
        return PersonTexture()
    if spec == "mottled":
        return _with_clothes(mottled, mottled, mix_cell=0.09)
    if spec == "mottled-fine":
        return _with_clothes(mottled, mottled, mix_cell=0.03)
    if spec == "mottled-coarse":
        return _with_clothes(mottled, mottled, mix_cell=0.25)
    if spec == "backdrop":
        same = _solid(look.backdrop_albedo(), contrast=0.08)
        return _with_clothes(same, same)
    if spec == "dark":
        return _with_clothes(_solid((0.04, 0.04, 0.05)), _solid((0.05, 0.05, 0.06)))
    if spec == "light":
        return _with_clothes(_solid((0.86, 0.86, 0.83)), _solid((0.80, 0.80, 0.78)))
    if spec == "saturated":
        return _with_clothes(_solid((0.85, 0.05, 0.04), 0.2), _solid((0.04, 0.10, 0.80), 0.2))
    if spec == "two-piece":
        return _with_clothes(_solid((0.82, 0.80, 0.72)), _solid((0.08, 0.08, 0.10)))
    seed = _seed_of(spec, "clothing", CLOTHING_PRESETS)
    rng = np.random.default_rng([seed, 4204])
    kind = int(rng.integers(4))
    if kind == 0:  # the backdrop's colour, a little off
        same = _solid(look.backdrop_albedo() * rng.uniform(0.9, 1.1, 3), contrast=0.1)
        return _with_clothes(same, same)
    if kind == 1:  # two solid colours
        return _with_clothes(_solid(rng.uniform(0.03, 0.9, 3)), _solid(rng.uniform(0.03, 0.9, 3)))
    # mottled, at a random scale
    pair = MaterialLook(
        tuple(float(v) for v in rng.uniform(0.1, 0.8, 3)),  # type: ignore[arg-type]
        tuple(float(v) for v in rng.uniform(0.1, 0.8, 3)),  # type: ignore[arg-type]
        contrast=float(rng.uniform(0.1, 0.5)),
    )
    return _with_clothes(pair, pair, mix_cell=float(rng.choice([0.03, 0.09, 0.25])))


def describe(look: StudioLook, clothing: str) -> str:
    """One line for logs and benchmark tables."""
    lights = len(look.studio.lights)
    return f"studio {look.name} ({lights} lights), clothing {clothing}"


__all__ = [
    "BACKDROPS",
    "CLOTHING_PRESETS",
    "STUDIO_PRESETS",
    "AppearanceError",
    "CameraResponse",
    "CameraSpread",
    "StudioLook",
    "check_clothing",
    "check_studio",
    "clothing_texture",
    "colour_temperature",
    "describe",
    "studio_look",
]
