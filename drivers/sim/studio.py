"""The empty simulated studio: a tiled floor, a round backdrop, a ceiling and the lights.

The studio is a closed cylinder around the capture volume (floor z = 0, backdrop wall of
radius ``wall_radius``, ceiling at ``ceiling_height``), so every camera ray inside it hits
exactly one static surface. Its intersection is analytic (exact, and cheaper than a mesh);
the renderer casts it once per camera and caches the result.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from drivers.sim.texture import RGB, StudioTexture


class StudioError(ValueError):
    """A studio that cannot film the given cameras (e.g. a camera outside its walls)."""


class Surface(enum.IntEnum):
    """Which static surface a ray hits."""

    FLOOR = 0
    BACKDROP = 1
    CEILING = 2


@dataclass(frozen=True)
class DirectionalLight:
    """A distant light (a sun-like softbox far away).

    direction : unit vector from the scene *toward* the light (normalised on creation)
    intensity : irradiance on a surface facing the light, in units of reflectance
    angular_radius_deg : apparent size of the light; > 0 gives soft shadow edges
    """

    direction: tuple[float, float, float]
    intensity: float
    colour: RGB = (1.0, 1.0, 1.0)
    angular_radius_deg: float = 3.0

    def __post_init__(self) -> None:
        d = np.asarray(self.direction, dtype=np.float64)
        norm = float(np.linalg.norm(d))
        if not norm > 0:
            raise StudioError("DirectionalLight.direction must be a non-zero vector")
        object.__setattr__(self, "direction", tuple(float(c) for c in d / norm))

    @property
    def vector(self) -> np.ndarray:
        """direction : (3,) float32, unit"""
        return np.asarray(self.direction, dtype=np.float32)

    @property
    def radiance(self) -> np.ndarray:
        """intensity x colour : (3,) float32"""
        return np.float32(self.intensity) * np.asarray(self.colour, dtype=np.float32)

    def sample_directions(self, count: int) -> np.ndarray:
        """Fixed, evenly spread directions over the light's disc: (count, 3) float64, unit.

        A deterministic spiral (no RNG), so shadows are the same in every frame.
        """
        axis = np.asarray(self.direction)
        if count <= 1 or self.angular_radius_deg <= 0:
            return axis[None, :]
        helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        u = np.cross(axis, helper)
        u /= np.linalg.norm(u)
        v = np.cross(axis, u)
        k = np.arange(count)
        radius = np.tan(np.radians(self.angular_radius_deg)) * np.sqrt((k + 0.5) / count)
        angle = k * np.pi * (3.0 - np.sqrt(5.0))  # golden angle
        dirs = axis + radius[:, None] * (np.cos(angle)[:, None] * u + np.sin(angle)[:, None] * v)
        return dirs / np.linalg.norm(dirs, axis=1, keepdims=True)


DEFAULT_LIGHTS: tuple[DirectionalLight, ...] = (
    DirectionalLight((0.45, -0.55, 1.0), 0.30),  # key, high front-right
    DirectionalLight((-0.6, 0.5, 0.8), 0.13, colour=(0.95, 0.97, 1.0)),  # fill
)


@dataclass(frozen=True)
class Studio:
    """Geometry, look and lighting of the empty studio (world metres, +z up).

    shadow_samples : samples per light for the person's soft shadow on the floor
    shadow_cell : resolution (m) of the floor shadow map
    body_shadows : the person shadows itself (an arm on the trunk); hard-edged, one ray
        per light and lit pixel
    """

    wall_radius: float = 6.0
    ceiling_height: float = 6.0
    texture: StudioTexture = field(default_factory=StudioTexture)
    lights: tuple[DirectionalLight, ...] = DEFAULT_LIGHTS
    ambient: float = 0.55
    shadow_samples: int = 4
    shadow_cell: float = 0.01
    body_shadows: bool = False

    def __post_init__(self) -> None:
        if not (self.wall_radius > 0 and self.ceiling_height > 0):
            raise StudioError("wall_radius and ceiling_height must be > 0")
        if self.shadow_samples < 1 or not self.shadow_cell > 0:
            raise StudioError("shadow_samples must be >= 1 and shadow_cell > 0")

    def check_inside(self, camera_id: str, center: np.ndarray) -> None:
        """Raise :class:`StudioError` if a camera centre (3,) lies outside the studio."""
        radius = float(np.hypot(center[0], center[1]))
        if radius >= self.wall_radius or not 0.0 < center[2] < self.ceiling_height:
            raise StudioError(
                f"camera {camera_id} at {np.round(center, 3).tolist()} is outside the studio "
                f"(wall radius {self.wall_radius} m, ceiling {self.ceiling_height} m); "
                "enlarge Studio.wall_radius / ceiling_height or fix the camera's R, t"
            )

    def intersect(
        self, origin: np.ndarray, directions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """First static surface along rays from one origin inside the studio.

        origin : (3,) float, metres
        directions : (N, 3) float, unit
        returns : depth (N,) float32 metres along each ray, surface (N,) uint8 ``Surface``
        """
        o = np.asarray(origin, dtype=np.float64)
        d = np.asarray(directions, dtype=np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            a = d[:, 0] ** 2 + d[:, 1] ** 2
            b = 2.0 * (o[0] * d[:, 0] + o[1] * d[:, 1])
            c = o[0] ** 2 + o[1] ** 2 - self.wall_radius**2  # < 0: the origin is inside
            wall = np.where(a > 1e-12, (-b + np.sqrt(b * b - 4.0 * a * c)) / (2.0 * a), np.inf)
            floor = np.where(d[:, 2] < 0, -o[2] / d[:, 2], np.inf)
            ceiling = np.where(d[:, 2] > 0, (self.ceiling_height - o[2]) / d[:, 2], np.inf)
        depths = np.stack([floor, wall, ceiling], axis=1)
        surface = np.argmin(depths, axis=1).astype(np.uint8)
        depth = np.take_along_axis(depths, surface[:, None].astype(np.intp), axis=1)[:, 0]
        return depth.astype(np.float32), surface

    def normals(self, points: np.ndarray, surface: np.ndarray) -> np.ndarray:
        """Inward surface normals: points (N, 3), surface (N,) -> (N, 3) float32, unit."""
        n = np.zeros((len(points), 3), dtype=np.float32)
        n[surface == Surface.FLOOR] = (0.0, 0.0, 1.0)
        n[surface == Surface.CEILING] = (0.0, 0.0, -1.0)
        wall = surface == Surface.BACKDROP
        radial = np.asarray(points, dtype=np.float32)[wall, :2]
        n[wall, :2] = -radial / np.linalg.norm(radial, axis=1, keepdims=True)
        return n

    def irradiance(self, normals: np.ndarray) -> np.ndarray:
        """Ambient + Lambertian light, unshadowed: normals (N, 3) unit -> (N, 3) float32."""
        total = np.full((len(normals), 3), self.ambient, dtype=np.float32)
        for light in self.lights:
            cos = np.maximum(np.asarray(normals, np.float32) @ light.vector, 0.0)
            total += cos[:, None] * light.radiance
        return total

    def floor_shadow_ratio(self, sun_visible: np.ndarray) -> np.ndarray:
        """Floor brightness relative to the unshadowed floor, given light visibility.

        sun_visible : (N, n_lights) float in [0, 1], fraction of each light's samples seen
        returns : (N, 3) float32 in (0, 1]
        """
        full = np.full(3, self.ambient, dtype=np.float32)
        shadowed = np.full((len(sun_visible), 3), self.ambient, dtype=np.float32)
        for k, light in enumerate(self.lights):
            direct = max(light.direction[2], 0.0) * light.radiance
            full += direct
            shadowed += np.asarray(sun_visible[:, k], np.float32)[:, None] * direct
        return shadowed / full

    def radiance(self, points: np.ndarray, surface: np.ndarray) -> np.ndarray:
        """Lit colour of the empty studio: points (N, 3), surface (N,) -> (N, 3) float32."""
        albedo = np.empty((len(points), 3), dtype=np.float32)
        for kind, look in (
            (Surface.FLOOR, self.texture.floor),
            (Surface.BACKDROP, self.texture.backdrop),
            (Surface.CEILING, self.texture.ceiling),
        ):
            on = surface == kind
            if on.any():
                albedo[on] = look(points[on])
        return albedo * self.irradiance(self.normals(points, surface))
