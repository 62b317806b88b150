"""Calibration takes of the simulated rig: a printed board carried through the volume and
laid on the floor, or a static textured scene for structure from motion.

Both are filmed by :class:`drivers.sim.render.Renderer` with the rig's cameras, lens
distortion, lighting and sensor noise, exactly as the person is. The printed pattern is
an image handed in by the caller (``PrintedTarget``), so this module knows nothing of
ChArUco (``drivers`` never imports ``stc_service``); the take returns images, and the
caller writes them as a recorded capture.

Target plane coordinates: (u, v, w) metres with u right and v down the printed image from
its top-left corner, w into the target (away from the printed face) — OpenCV's board
frame when the image is exactly a ChArUco board's squares area.

The renderer samples one ray per pixel at the pixel centre, so the printed image is
pre-blurred (``blur_m``, like a slightly soft print or lens) to keep it from aliasing;
``supersampling`` > 1 renders s x s rays per pixel and averages them (slower, sharper).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from drivers.config import CameraConfig, RigConfig
from drivers.sim.render import Renderer, SurfaceMesh
from drivers.sim.texture import DEFAULT_LOOKS, MaterialLook, PersonTexture

TARGET_FRONT = len(DEFAULT_LOOKS)
"""Material code of the printed face."""
TARGET_BACK = TARGET_FRONT + 1
"""Material code of the target's plain back (a one-sided board, like a real one)."""
PATTERN = TARGET_FRONT + 2
"""Material code of the SfM props' tiled random pattern."""
_EXTRA_LOOKS = (
    MaterialLook((0.85, 0.85, 0.85), (0.85, 0.85, 0.85), contrast=0.0),
    MaterialLook((0.35, 0.33, 0.30), (0.38, 0.36, 0.33), contrast=0.1),
    MaterialLook((0.5, 0.5, 0.5), (0.5, 0.5, 0.5), contrast=0.0),
)
_PAPER_BLACK, _PAPER_WHITE = 0.04, 0.86
"""Reflectance of the print's black and white."""
_NOISE_STREAM = 7


class CalibrationTakeError(ValueError):
    """A calibration take that cannot be filmed (target, poses, options)."""


@dataclass(frozen=True, eq=False)
class PrintedTarget:
    """A flat printed target.

    image : (H, W) uint8 grey, covering [0, width_m] x [0, height_m] of the target plane
    margin_m : white paper around the image; thickness_m : the board's thickness
    blur_m : Gaussian blur of the print (anti-aliasing), metres on the target
    """

    image: np.ndarray
    width_m: float
    height_m: float
    margin_m: float = 0.04
    thickness_m: float = 0.005
    blur_m: float = 0.006

    def __post_init__(self) -> None:
        image = np.asarray(self.image)
        if image.ndim != 2 or image.dtype != np.uint8 or min(image.shape) < 2:
            raise CalibrationTakeError("PrintedTarget.image must be a (H, W) uint8 grey image")
        if not (self.width_m > 0 and self.height_m > 0 and self.margin_m >= 0):
            raise CalibrationTakeError("PrintedTarget sizes must be > 0 (margin >= 0)")
        if not (self.thickness_m > 0 and self.blur_m >= 0):
            raise CalibrationTakeError("PrintedTarget thickness must be > 0 and blur >= 0")

    @property
    def px_per_m(self) -> float:
        return self.image.shape[1] / self.width_m

    def albedo_image(self) -> np.ndarray:
        """Reflectance of the print, blurred: (H, W) float32."""
        albedo: np.ndarray = _PAPER_BLACK + (_PAPER_WHITE - _PAPER_BLACK) * (
            self.image.astype(np.float32) / 255.0
        )
        sigma = self.blur_m * self.px_per_m
        if sigma > 0.3:
            albedo = cv2.GaussianBlur(albedo, (0, 0), sigma, borderType=cv2.BORDER_REPLICATE)
        return albedo


@dataclass(frozen=True)
class TargetPose:
    """target -> world: x_world = R @ (u, v, w) + t. R (3, 3), t (3,)."""

    R: np.ndarray
    t: np.ndarray
    on_floor: bool = False

    def corners(self, target: PrintedTarget) -> np.ndarray:
        """The printed image's corners in the world: (4, 3) float64."""
        uv = np.array(
            [
                [0, 0, 0],
                [target.width_m, 0, 0],
                [target.width_m, target.height_m, 0],
                [0, target.height_m, 0],
            ],
            dtype=np.float64,
        )
        return uv @ self.R.T + self.t


def floor_pose(
    target: PrintedTarget, center_xy: tuple[float, float] = (0.0, 0.0), yaw_deg: float = 0.0
) -> TargetPose:
    """The target lying printed face up on the floor, its centre at (x, y), its u axis at
    ``yaw_deg`` from world +x (so v runs along world -y at yaw 0); the printed face is
    ``thickness_m`` above the floor."""
    yaw = math.radians(yaw_deg)
    u_axis = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    w_axis = np.array([0.0, 0.0, -1.0])
    R = np.column_stack([u_axis, np.cross(w_axis, u_axis), w_axis])
    centre = np.array([center_xy[0], center_xy[1], target.thickness_m])
    t = centre - R @ np.array([target.width_m / 2.0, target.height_m / 2.0, 0.0])
    return TargetPose(R, t, on_floor=True)


def carried_poses(
    rig: RigConfig,
    target: PrintedTarget,
    count: int,
    rng: np.random.Generator,
    tilt_deg: float = 40.0,
    height_range: tuple[float, float] = (0.5, 1.9),
) -> list[TargetPose]:
    """Poses of a target carried through the volume, each turned toward one camera.

    The cameras take turns (a seeded shuffle), so every camera faces the printed side of
    some poses; each pose tilts by up to ``tilt_deg`` off that camera and rolls freely,
    which gives the views of many angles a lens calibration needs.
    """
    if count < 1:
        raise CalibrationTakeError(f"carried pose count must be >= 1, got {count}")
    lo = np.array(rig.volume.min, dtype=np.float64)
    hi = np.array(rig.volume.max, dtype=np.float64)
    centres = np.array([c.center for c in rig.cameras])
    order = np.concatenate(
        [rng.permutation(len(centres)) for _ in range(count // len(centres) + 1)]
    )
    half = np.array([target.width_m, target.height_m, 0.0]) / 2.0
    poses = []
    for k in range(count):
        middle = (lo + hi) / 2.0
        spread = np.maximum((hi - lo) / 2.0 - 0.3, 0.05)
        p = middle + rng.uniform(-1.0, 1.0, 3) * spread
        p[2] = rng.uniform(*height_range)
        towards = centres[order[k]] - p
        normal = _tilted(towards / np.linalg.norm(towards), math.radians(tilt_deg), rng)
        R = _frame_facing(normal, rng.uniform(0.0, 2.0 * math.pi))
        t = p - R @ half
        lowest = float(TargetPose(R, t).corners(target)[:, 2].min())
        if lowest < 0.05:  # keep it off the floor
            t[2] += 0.05 - lowest
        poses.append(TargetPose(R, t))
    return poses


def closeup_poses(
    cameras: Sequence[CameraConfig],
    target: PrintedTarget,
    per_camera: int,
    rng: np.random.Generator,
    distance_range: tuple[float, float] = (1.5, 2.4),
    tilt_range_deg: tuple[float, float] = (25.0, 50.0),
) -> list[TargetPose]:
    """Poses close in front of each camera in turn, strongly tilted and off-centre.

    Like the intrinsics pass of a real calibration: a near, tilted board fills a good part
    of one camera's image, which pins down its focal length, principal point and lens
    distortion far better than distant views of the board shared by many cameras.
    """
    poses = []
    half = np.array([target.width_m, target.height_m, 0.0]) / 2.0
    for cam in cameras:
        axis = cam.R_array[2]  # optical axis in the world
        for _ in range(per_camera):
            ray = _tilted(axis, math.radians(12.0), rng)
            p = cam.center + rng.uniform(*distance_range) * ray
            towards = cam.center - p
            towards /= np.linalg.norm(towards)
            tilt = math.radians(rng.uniform(*tilt_range_deg))
            normal = _tilted_exactly(towards, tilt, rng)
            R = _frame_facing(normal, rng.uniform(0.0, 2.0 * math.pi))
            t = p - R @ half
            lowest = float(TargetPose(R, t).corners(target)[:, 2].min())
            if lowest < 0.05:
                t[2] += 0.05 - lowest
            poses.append(TargetPose(R, t))
    return poses


def _frame_facing(normal: np.ndarray, roll: float) -> np.ndarray:
    """Target -> world rotation whose printed face looks along ``normal``, rolled."""
    w_axis = -normal
    helper = np.array([0.0, 0.0, 1.0]) if abs(w_axis[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u0 = np.cross(helper, w_axis)
    u0 /= np.linalg.norm(u0)
    v0 = np.cross(w_axis, u0)
    u_axis = math.cos(roll) * u0 + math.sin(roll) * v0
    return np.column_stack([u_axis, np.cross(w_axis, u_axis), w_axis])


def _tilted_exactly(direction: np.ndarray, angle: float, rng: np.random.Generator) -> np.ndarray:
    """A unit vector exactly ``angle`` (rad) from ``direction``, in a random azimuth."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(direction[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    a = np.cross(direction, helper)
    a /= np.linalg.norm(a)
    b = np.cross(direction, a)
    phi = rng.uniform(0.0, 2.0 * math.pi)
    return math.cos(angle) * direction + math.sin(angle) * (math.cos(phi) * a + math.sin(phi) * b)


def _tilted(direction: np.ndarray, max_angle: float, rng: np.random.Generator) -> np.ndarray:
    """A unit vector up to ``max_angle`` (rad) from ``direction``, uniform over the cap."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(direction[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    a = np.cross(direction, helper)
    a /= np.linalg.norm(a)
    b = np.cross(direction, a)
    cos_t = rng.uniform(math.cos(max_angle), 1.0)
    sin_t = math.sqrt(1.0 - cos_t * cos_t)
    phi = rng.uniform(0.0, 2.0 * math.pi)
    return cos_t * direction + sin_t * (math.cos(phi) * a + math.sin(phi) * b)


def target_mesh(target: PrintedTarget, pose: TargetPose) -> SurfaceMesh:
    """The target as a thin two-sided slab: the printed face and a plain back."""
    m = target.margin_m
    u = np.array([-m, target.width_m + m, target.width_m + m, -m])
    v = np.array([-m, -m, target.height_m + m, target.height_m + m])
    front = np.column_stack([u, v, np.zeros(4)])
    back = np.column_stack([u, v, np.full(4, target.thickness_m)])
    local = np.concatenate([front, back])
    vertices = local @ pose.R.T + pose.t
    faces = np.array([[0, 1, 2], [0, 2, 3], [4, 6, 5], [4, 7, 6]])
    material = np.array([TARGET_FRONT] * 4 + [TARGET_BACK] * 4)
    return SurfaceMesh(vertices, faces, local, material)


@dataclass(frozen=True, eq=False)
class _TakeTexture(PersonTexture):
    """The person's looks plus the printed target and the props' pattern (image look-ups).

    texcoords of TARGET_FRONT points are target-plane (u, v, 0) metres; of PATTERN points
    (u, v, 0) metres into the tiled ``pattern`` image at ``pattern_px_per_m``.
    """

    looks: tuple[MaterialLook, ...] = DEFAULT_LOOKS + _EXTRA_LOOKS
    target: np.ndarray = field(default_factory=lambda: np.ones((2, 2), np.float32))
    target_px_per_m: float = 1.0
    pattern: np.ndarray = field(default_factory=lambda: np.ones((2, 2), np.float32))
    pattern_px_per_m: float = 1.0

    def albedo(self, texcoords: np.ndarray, material: np.ndarray) -> np.ndarray:
        material = np.asarray(material)
        out = super().albedo(texcoords, material)
        front = material == TARGET_FRONT
        if front.any():
            grey = _bilinear(self.target, texcoords[front, :2] * self.target_px_per_m, False)
            out[front] = grey[:, None]
        pattern = material == PATTERN
        if pattern.any():
            grey = _bilinear(self.pattern, texcoords[pattern, :2] * self.pattern_px_per_m, True)
            out[pattern] = grey[:, None]
        return out


def _bilinear(image: np.ndarray, uv: np.ndarray, wrap: bool) -> np.ndarray:
    """Bilinear look-up at image coordinates (N, 2) (pixel (i, j) covers [j, j+1] x [i, i+1]).

    Outside the image: white paper (``wrap`` False) or the image tiled (``wrap`` True).
    """
    h, w = image.shape
    x = uv[:, 0].astype(np.float64) - 0.5
    y = uv[:, 1].astype(np.float64) - 0.5
    x0 = np.floor(x).astype(np.int64)
    y0 = np.floor(y).astype(np.int64)
    fx = (x - x0).astype(np.float32)
    fy = (y - y0).astype(np.float32)

    def at(r: np.ndarray, c: np.ndarray) -> np.ndarray:
        if wrap:
            return image[r % h, c % w]
        return image[np.clip(r, 0, h - 1), np.clip(c, 0, w - 1)]

    top = at(y0, x0) * (1 - fx) + at(y0, x0 + 1) * fx
    bottom = at(y0 + 1, x0) * (1 - fx) + at(y0 + 1, x0 + 1) * fx
    value = top * (1 - fy) + bottom * fy
    if not wrap:
        outside = (uv[:, 0] < 0) | (uv[:, 1] < 0) | (uv[:, 0] > w) | (uv[:, 1] > h)
        value[outside] = _PAPER_WHITE
    return value.astype(np.float32)


class TakeOptions(BaseModel):
    """How a calibration take is filmed.

    carried_poses : board poses carried through the volume (the floor frame comes last)
    closeups_per_camera : board poses close in front of each camera (they come first)
    noise_sigma : sensor noise, 8-bit grey levels (the person's default)
    supersampling : rays per pixel side (1 = the renderer's own, fastest)
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    carried_poses: int = Field(default=40, ge=1)
    closeups_per_camera: int = Field(default=2, ge=0)
    closeup_cameras: tuple[str, ...] | None = None
    """Cameras that get close-ups (None: every camera)."""
    seed: int = Field(default=0, ge=0)
    noise_sigma: float = Field(default=2.0, ge=0.0)
    supersampling: int = Field(default=1, ge=1, le=4)
    tilt_deg: float = Field(default=40.0, ge=0.0, le=80.0)
    floor_center_xy: tuple[float, float] = (0.0, 0.0)
    floor_yaw_deg: float = 0.0


class _Filming:
    """Renders meshes with a rig's cameras, optionally supersampled."""

    def __init__(
        self, cameras: Sequence[CameraConfig], texture: _TakeTexture, options: TakeOptions
    ) -> None:
        self.cameras = tuple(cameras)
        self.options = options
        s = options.supersampling
        hi_res = [_supersampled(c, s) for c in self.cameras]
        self.renderer = Renderer(
            hi_res,
            seed=options.seed,
            noise_sigma=options.noise_sigma if s == 1 else 0.0,
            texture=texture,
        )

    def film(self, mesh: SurfaceMesh, index: int) -> dict[str, np.ndarray]:
        images = self.renderer.render(mesh, frame_index=index)
        return {c.id: self._expose(c, k, images[c.id], index) for k, c in enumerate(self.cameras)}

    def clean_plates(self) -> dict[str, np.ndarray]:
        return {
            c.id: self._expose(c, k, self.renderer.clean_plate(c.id), 10_000)
            for k, c in enumerate(self.cameras)
        }

    def _expose(self, cam: CameraConfig, k: int, image: np.ndarray, index: int) -> np.ndarray:
        s = self.options.supersampling
        if s == 1:
            return image
        linear = image.reshape(cam.height, s, cam.width, s, 3).astype(np.float32).mean(axis=(1, 3))
        if self.options.noise_sigma > 0:
            rng = np.random.default_rng([self.options.seed, _NOISE_STREAM, k, index])
            linear += rng.standard_normal(linear.shape, dtype=np.float32) * np.float32(
                self.options.noise_sigma
            )
        return (np.clip(linear, 0.0, 255.0) + 0.5).astype(np.uint8)


def _supersampled(cam: CameraConfig, s: int) -> CameraConfig:
    """The camera at s times the resolution whose s x s pixel blocks average to its pixels."""
    if s == 1:
        return cam
    K = cam.K_array.copy()
    K[0, 0] *= s
    K[1, 1] *= s
    K[0, 2] = s * K[0, 2] + (s - 1) / 2.0  # pixel centres: block of pixel j spans s*j .. s*j+s-1
    K[1, 2] = s * K[1, 2] + (s - 1) / 2.0
    return cam.model_copy(
        update={
            "width": cam.width * s,
            "height": cam.height * s,
            "K": tuple(map(tuple, K.tolist())),
        }
    )


class BoardTake:
    """The rig films a printed board carried through the volume, then lying on the floor.

    The first frames show the board close in front of each camera in turn
    (``closeups_per_camera`` each, for the lenses), then ``carried_poses`` frames the
    board carried through the volume (shared by many cameras, for the rig), and the last
    frame, ``floor_frame``, the board lying on the floor at ``floor_center_xy`` /
    ``floor_yaw_deg`` (for the world frame).
    """

    def __init__(
        self, rig: RigConfig, target: PrintedTarget, options: TakeOptions | None = None
    ) -> None:
        self.rig = rig
        self.target = target
        self.options = options or TakeOptions()
        rng = np.random.default_rng([self.options.seed, 1])
        chosen = self.options.closeup_cameras
        near = [c for c in rig.cameras if chosen is None or c.id in chosen]
        closeups = closeup_poses(near, target, self.options.closeups_per_camera, rng)
        carried = carried_poses(rig, target, self.options.carried_poses, rng, self.options.tilt_deg)
        floor = floor_pose(target, self.options.floor_center_xy, self.options.floor_yaw_deg)
        self.poses: tuple[TargetPose, ...] = (*closeups, *carried, floor)
        texture = _TakeTexture(target=target.albedo_image(), target_px_per_m=target.px_per_m)
        self._filming = _Filming(rig.cameras, texture, self.options)

    @property
    def frame_count(self) -> int:
        return len(self.poses)

    @property
    def floor_frame(self) -> int:
        return len(self.poses) - 1

    def frame(self, index: int) -> dict[str, np.ndarray]:
        """Every camera's image of frame ``index``: id -> (H, W, 3) uint8 RGB."""
        if not 0 <= index < self.frame_count:
            raise CalibrationTakeError(f"frame {index} outside 0..{self.frame_count - 1}")
        return self._filming.film(target_mesh(self.target, self.poses[index]), index)

    def frames(self) -> Iterator[tuple[int, dict[str, np.ndarray]]]:
        for k in range(self.frame_count):
            yield k, self.frame(k)

    def clean_plates(self) -> dict[str, np.ndarray]:
        return self._filming.clean_plates()


class SceneOptions(BaseModel):
    """The static textured scene for structure from motion."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    pillars: int = Field(default=6, ge=1, le=16)
    pillar_size_m: tuple[float, float, float] = (0.3, 0.3, 1.6)
    pillar_ring_m: float = Field(default=1.5, gt=0.0)
    """Distance of the pillars from the volume's vertical axis (clear of the floor board)."""
    pattern_cell_m: float = Field(default=0.05, gt=0.0)
    """Feature size of the random pattern on the props."""
    with_floor_target: bool = True
    """Lay the printed target on the floor too (it gives SfM the world frame and scale)."""


class TexturedSceneTake:
    """The rig films a static scene: textured pillars around the volume's edge, and the
    printed target on the floor. One frame (a static scene looks the same in every one)."""

    def __init__(
        self,
        rig: RigConfig,
        target: PrintedTarget,
        options: TakeOptions | None = None,
        scene: SceneOptions | None = None,
    ) -> None:
        self.rig = rig
        self.target = target
        self.options = options or TakeOptions()
        self.scene = scene or SceneOptions()
        rng = np.random.default_rng([self.options.seed, 2])
        pattern, px_per_m = _random_pattern(rng, self.scene.pattern_cell_m)
        meshes = _pillars(rig, self.scene, rng)
        self.floor = floor_pose(target, self.options.floor_center_xy, self.options.floor_yaw_deg)
        if self.scene.with_floor_target:
            meshes.append(target_mesh(target, self.floor))
        self.mesh = SurfaceMesh.concatenate(meshes)
        texture = _TakeTexture(
            target=target.albedo_image(),
            target_px_per_m=target.px_per_m,
            pattern=pattern,
            pattern_px_per_m=px_per_m,
        )
        self._filming = _Filming(rig.cameras, texture, self.options)

    @property
    def frame_count(self) -> int:
        return 1

    @property
    def floor_frame(self) -> int:
        return 0

    def frame(self, index: int) -> dict[str, np.ndarray]:
        if index != 0:
            raise CalibrationTakeError(f"a static scene take has frame 0 only, not {index}")
        return self._filming.film(self.mesh, 0)

    def frames(self) -> Iterator[tuple[int, dict[str, np.ndarray]]]:
        yield 0, self.frame(0)

    def clean_plates(self) -> dict[str, np.ndarray]:
        return self._filming.clean_plates()


def _random_pattern(rng: np.random.Generator, cell_m: float) -> tuple[np.ndarray, float]:
    """A tileable high-contrast blob pattern: (N, N) float32 reflectance, pixels per metre."""
    px_per_m = 8.0 / cell_m
    n = 1024
    noise = rng.standard_normal((n, n)).astype(np.float32)
    f2 = np.fft.fftfreq(n)[:, None] ** 2 + np.fft.fftfreq(n)[None, :] ** 2
    sigma_px = 3.0  # a Gaussian low-pass in the frequency domain: periodic, so it tiles
    gain = np.exp(-2.0 * math.pi**2 * sigma_px**2 * f2)
    blob = np.real(np.fft.ifft2(np.fft.fft2(noise) * gain)).astype(np.float32)
    blob = (blob - blob.mean()) / (blob.std() + 1e-9)
    return np.clip(0.45 + 0.22 * blob, 0.05, 0.9).astype(np.float32), px_per_m


def _pillars(rig: RigConfig, scene: SceneOptions, rng: np.random.Generator) -> list[SurfaceMesh]:
    """Upright textured boxes on a ring around the volume's axis (their faces' texcoords
    are metres into the pattern, each face its own part of it)."""
    centre = (np.array(rig.volume.min) + np.array(rig.volume.max)) / 2.0
    radius = scene.pillar_ring_m
    sx, sy, sz = scene.pillar_size_m
    meshes = []
    for k in range(scene.pillars):
        angle = 2.0 * math.pi * (k + rng.uniform(-0.2, 0.2)) / scene.pillars
        base = centre[:2] + radius * np.array([math.cos(angle), math.sin(angle)])
        yaw = rng.uniform(0.0, math.pi / 2.0)
        meshes.append(_box(base, yaw, (sx, sy, sz), offset=np.array([7.3 * k, 3.1 * k])))
    return meshes


def _box(
    base_xy: np.ndarray, yaw: float, size: tuple[float, float, float], offset: np.ndarray
) -> SurfaceMesh:
    """An upright box standing on the floor: four textured sides and a top (20 vertices)."""
    sx, sy, sz = size
    c, s = math.cos(yaw), math.sin(yaw)
    axes = np.array([[c, s], [-s, c]])
    corners = np.array([[-sx, -sy], [sx, -sy], [sx, sy], [-sx, sy]]) / 2.0 @ axes + base_xy
    vertices: list[list[float]] = []
    texcoords: list[list[float]] = []
    faces: list[list[int]] = []
    along = 0.0
    for i in range(4):
        a, b = corners[i], corners[(i + 1) % 4]
        width = float(np.linalg.norm(b - a))
        quad = [[*a, 0.0], [*b, 0.0], [*b, sz], [*a, sz]]
        uv = [[along, sz], [along + width, sz], [along + width, 0.0], [along, 0.0]]
        n = len(vertices)
        vertices.extend(quad)
        texcoords.extend([[u + offset[0], v + offset[1], 0.0] for u, v in uv])
        faces.extend([[n, n + 1, n + 2], [n, n + 2, n + 3]])
        along += width + 0.5
    n = len(vertices)
    vertices.extend([[*p, sz] for p in corners])
    texcoords.extend([[p[0] + offset[0] + 3.0, p[1] + offset[1] + 3.0, 0.0] for p in corners])
    faces.extend([[n, n + 1, n + 2], [n, n + 2, n + 3]])
    return SurfaceMesh(
        np.array(vertices),
        np.array(faces),
        np.array(texcoords),
        np.full(len(vertices), PATTERN),
    )
