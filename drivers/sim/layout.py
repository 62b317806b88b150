"""Simulated studio layout: camera poses on rings around the capture volume, and coverage.

``sim_rig()`` builds the default 50-camera rig (``rig_config/sim-50.yaml``): four rings of
2048x1088 cameras (2/3" CMV2000-class sensor, 5.5 um pixels) around the 2 x 2 x 2.3 m
volume.  Each ring gets one nominal lens, the longest (in 0.1 mm steps) with which every
camera of the ring sees the whole volume, distortion included, with a margin; each camera
then gets its own small calibration differences (focal length, principal point, lens
distortion, mounting), drawn from a seeded generator, so the rig is deterministic.

Convention (OpenCV): camera x right, y down, z forward; ``x_cam = R @ x_world + t``.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike

from drivers.config import (
    ActorConfig,
    CameraConfig,
    RigConfig,
    TriggerConfig,
    VolumeConfig,
)

SENSOR_WIDTH = 2048
SENSOR_HEIGHT = 1088
PIXEL_PITCH_MM = 0.0055
DEFAULT_SEED = 50


class LayoutError(ValueError):
    """A rig layout that cannot work (a camera inside the volume, a degenerate aim...)."""


@dataclass(frozen=True)
class RingSpec:
    """One ring of cameras on a horizontal circle around the volume's vertical axis.

    ``count`` is the ring's share of the 50-camera rig; other rig sizes scale it.
    ``portrait`` mounts the camera rolled 90 degrees (long image side vertical, image +x
    pointing up in the world), which suits a standing person.
    """

    height: float
    """camera height above the floor, m"""
    radius: float
    """horizontal distance from the volume's vertical axis, m"""
    count: int
    target_height: float
    """the height at which the optical axes cross the vertical axis, m"""
    portrait: bool = True


DEFAULT_RINGS: tuple[RingSpec, ...] = (
    RingSpec(height=0.4, radius=3.5, count=12, target_height=0.6),
    RingSpec(height=1.2, radius=3.5, count=14, target_height=1.2),
    RingSpec(height=2.0, radius=3.5, count=14, target_height=1.75),
    RingSpec(height=3.0, radius=3.0, count=10, target_height=0.85, portrait=False),
)


@dataclass(frozen=True)
class CalibrationSpread:
    """How much calibrations differ between cameras (all drawn uniformly unless noted)."""

    k1: tuple[float, float] = (-0.12, 0.05)
    k2: tuple[float, float] = (-0.01, 0.03)
    tangential_sigma: float = 1e-4
    """p1, p2 ~ N(0, sigma)"""
    principal_offset_px: float = 12.0
    """|cx - W/2|, |cy - H/2| at most this, full resolution"""
    focal_spread: float = 0.005
    """fx = nominal * (1 + u), |u| <= focal_spread"""
    aspect_spread: float = 0.001
    """fy = fx * (1 + a), |a| <= aspect_spread"""
    position_sigma_m: float = 0.01
    """mounting error of the camera centre, m"""
    aim_sigma_m: float = 0.03
    """error of the aim point, m"""
    azimuth_jitter_deg: float = 1.0


def look_at(
    eye: ArrayLike, target: ArrayLike, up: ArrayLike = (0.0, 0.0, 1.0)
) -> tuple[np.ndarray, np.ndarray]:
    """World -> camera pose of a camera at ``eye`` looking at ``target``.

    eye, target, up : (3,) float, world metres (``up`` a direction: it appears pointing up
    in the image, i.e. along camera -y, as far as it is perpendicular to the view).
    Returns R : (3, 3) float, t : (3,) float with ``x_cam = R @ x_world + t``; the
    target lands on the optical axis (camera +z), at the principal point.
    """
    eye_v = np.asarray(eye, dtype=np.float64)
    forward = np.asarray(target, dtype=np.float64) - eye_v
    distance = float(np.linalg.norm(forward))
    if distance < 1e-9:
        raise LayoutError(f"look_at: eye and target coincide at {eye_v.tolist()}")
    forward /= distance
    right = np.cross(forward, np.asarray(up, dtype=np.float64))
    norm = float(np.linalg.norm(right))
    if norm < 1e-9:
        raise LayoutError("look_at: the view direction is parallel to 'up'; pass another up vector")
    right /= norm
    down = np.cross(forward, right)
    R = np.stack([right, down, forward])
    return R, -R @ eye_v


def ring_layout(
    ring: RingSpec,
    count: int,
    *,
    stagger: float = 0.0,
    spread: CalibrationSpread | None = None,
    rng: np.random.Generator | int = DEFAULT_SEED,
) -> tuple[np.ndarray, np.ndarray]:
    """Poses of ``count`` cameras evenly spaced on ``ring``, all aimed at its target.

    stagger : fraction of the ring's angular spacing by which the first camera is turned
    (rings with different staggers do not line up). ``spread`` adds mounting errors.
    Returns R : (count, 3, 3) float, t : (count, 3) float (world -> camera).
    """
    if count < 1:
        raise LayoutError(f"ring at {ring.height} m: count must be >= 1, got {count}")
    gen = np.random.default_rng(rng)
    step = 2.0 * math.pi / count
    rotations = np.empty((count, 3, 3))
    translations = np.empty((count, 3))
    for i in range(count):
        azimuth = (i + stagger) * step
        target = np.array([0.0, 0.0, ring.target_height])
        if spread is not None:
            azimuth += math.radians(gen.uniform(-1.0, 1.0) * spread.azimuth_jitter_deg)
        eye = np.array(
            [ring.radius * math.cos(azimuth), ring.radius * math.sin(azimuth), ring.height]
        )
        if spread is not None:
            eye += gen.normal(0.0, spread.position_sigma_m, 3)
            target += gen.normal(0.0, spread.aim_sigma_m, 3)
        # portrait: 'up' horizontal and across the view, so the image's +x points up
        vertical = np.array([0.0, 0.0, 1.0])
        up = np.cross(vertical, target - eye) if ring.portrait else vertical
        rotations[i], translations[i] = look_at(eye, target, up)
    return rotations, translations


def volume_outline(volume: VolumeConfig, samples_per_edge: int = 9) -> np.ndarray:
    """Points along the 12 edges of the volume box, (12 * samples_per_edge, 3) float."""
    lo, hi = np.asarray(volume.min), np.asarray(volume.max)
    corners = np.array(list(itertools.product(*zip(lo, hi, strict=True))))
    s = np.linspace(0.0, 1.0, samples_per_edge)[:, None]
    edges = [
        corners[a] + s * (corners[b] - corners[a])
        for a, b in itertools.combinations(range(8), 2)
        if np.count_nonzero(corners[a] != corners[b]) == 1
    ]
    return np.concatenate(edges)


def distorted_normalized(points_cam: np.ndarray, dist: ArrayLike) -> np.ndarray:
    """Apply the OpenCV lens model to camera-frame points (unit focal length, no offset).

    points_cam : (N, 3) float with z > 0 -> (N, 2) float distorted normalized coordinates.
    """
    if len(points_cam) == 0:
        return np.zeros((0, 2))
    projected, _ = cv2.projectPoints(
        np.ascontiguousarray(points_cam, dtype=np.float64).reshape(-1, 1, 3),
        np.zeros(3),
        np.zeros(3),
        np.eye(3),
        np.asarray(dist, dtype=np.float64),
    )
    return np.asarray(projected.reshape(-1, 2))


def monotone_radius(dist: ArrayLike, r_max: float = 3.0) -> float:
    """Normalized radius up to which the radial distortion keeps growing outwards.

    Beyond it the polynomial model folds back and would map far-off-axis points into the
    image; no real lens sees them. Returns ``inf`` if monotone up to ``r_max``.
    """
    coeffs = np.array(dist, dtype=np.float64)
    coeffs[2:4] = 0.0  # radial part only
    r = np.linspace(0.0, r_max, 3001)
    ray = np.stack([r, np.zeros_like(r), np.ones_like(r)], axis=1)
    r_distorted = distorted_normalized(ray, coeffs)[:, 0]
    falling = np.nonzero(np.diff(r_distorted) <= 0.0)[0]
    return float(r[falling[0]]) if len(falling) else math.inf


def visible(camera: CameraConfig, points: ArrayLike, margin_px: float = 0.0) -> np.ndarray:
    """Which points ``camera`` sees (field of view only; nothing occludes).

    points : (N, 3) float, world metres -> (N,) bool: in front of the camera, inside the
    lens model's valid field and projected (with distortion) at least ``margin_px``
    inside the image.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    cam_pts = pts @ camera.R_array.T + camera.t_array
    seen = cam_pts[:, 2] > 1e-6
    front = np.nonzero(seen)[0]
    normalized = cam_pts[front, :2] / cam_pts[front, 2:3]
    within_lens = np.hypot(normalized[:, 0], normalized[:, 1]) < monotone_radius(camera.dist)
    xd = distorted_normalized(cam_pts[front], camera.dist)
    K = camera.K_array
    u = K[0, 0] * xd[:, 0] + K[0, 1] * xd[:, 1] + K[0, 2]
    v = K[1, 1] * xd[:, 1] + K[1, 2]
    inside = (
        (u >= margin_px)
        & (u <= camera.width - margin_px)
        & (v >= margin_px)
        & (v <= camera.height - margin_px)
    )
    seen[front] = within_lens & inside
    return seen


def coverage(rig: RigConfig, points: ArrayLike, margin_px: float = 0.0) -> np.ndarray:
    """How many cameras of ``rig`` see each point: points (N, 3) float -> (N,) int."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    counts = np.zeros(len(pts), dtype=np.int64)
    for camera in rig.cameras:
        counts += visible(camera, pts, margin_px)
    return counts


def max_focal_to_fit(
    points_cam: np.ndarray,
    dist: ArrayLike,
    principal_point: tuple[float, float],
    size: tuple[int, int],
    aspect: float = 1.0,
    margin_px: float = 0.0,
) -> float:
    """Longest fx (px) with which every point projects ``margin_px`` inside the image.

    points_cam : (N, 3) float, camera frame, z > 0; fy = aspect * fx; size = (W, H).
    Pixel offsets from the principal point scale with fx, so each point bounds fx.
    """
    if np.any(points_cam[:, 2] <= 0):
        raise LayoutError("a point to fit lies behind the camera; aim the camera at the volume")
    xd = distorted_normalized(points_cam, dist)
    cx, cy = principal_point
    width, height = size
    bounds = [math.inf]
    for offsets, low, high in (
        (xd[:, 0], cx - margin_px, width - margin_px - cx),
        (aspect * xd[:, 1], cy - margin_px, height - margin_px - cy),
    ):
        bounds += list(high / offsets[offsets > 0]) + list(low / -offsets[offsets < 0])
    return float(min(bounds))


@dataclass(frozen=True)
class _Intrinsics:
    focal_factor: float
    aspect: float
    cx: float
    cy: float
    dist: tuple[float, float, float, float, float]


def _draw_intrinsics(
    spread: CalibrationSpread, width: int, height: int, gen: np.random.Generator
) -> _Intrinsics:
    # Redraw lenses whose polynomial folds back before the image corner (assuming a field
    # of view no wider than ~60 deg half-diagonal): such a model is not a real lens.
    for _ in range(1000):
        k1 = gen.uniform(*spread.k1)
        k2 = gen.uniform(*spread.k2)
        p1, p2 = gen.normal(0.0, spread.tangential_sigma, 2)
        dist = (round(k1, 6), round(k2, 6), round(p1, 8), round(p2, 8), 0.0)
        if monotone_radius(dist, r_max=1.8) == math.inf:
            break
    else:
        raise LayoutError(
            f"no k1 in {spread.k1}, k2 in {spread.k2} gives a lens that does not fold"
        )
    cx, cy = gen.uniform(-1.0, 1.0, 2) * spread.principal_offset_px
    return _Intrinsics(
        focal_factor=1.0 + gen.uniform(-1.0, 1.0) * spread.focal_spread,
        aspect=1.0 + gen.uniform(-1.0, 1.0) * spread.aspect_spread,
        cx=width / 2 + cx,
        cy=height / 2 + cy,
        dist=dist,
    )


def split_count(n_cameras: int, weights: Sequence[int]) -> list[int]:
    """Share ``n_cameras`` between rings in proportion to ``weights`` (largest remainder)."""
    total = sum(weights)
    if n_cameras < 1 or total < 1:
        raise LayoutError(f"need at least one camera and one ring, got {n_cameras} cameras")
    exact = [n_cameras * w / total for w in weights]
    counts = [math.floor(e) for e in exact]
    by_remainder = sorted(range(len(weights)), key=lambda i: counts[i] - exact[i])
    for i in by_remainder[: n_cameras - sum(counts)]:
        counts[i] += 1
    return counts


def sim_rig(
    n_cameras: int = 50,
    *,
    rings: Sequence[RingSpec] = DEFAULT_RINGS,
    volume: VolumeConfig | None = None,
    spread: CalibrationSpread | None = None,
    fit_margin: float = 0.03,
    fps: float = 30.0,
    name: str | None = None,
    rng: np.random.Generator | int = DEFAULT_SEED,
) -> RigConfig:
    """The simulated rig: ``n_cameras`` ``sim`` cameras ``cam00``... on ``rings``.

    fit_margin : fraction of the image height kept free around the volume's outline.
    The same arguments (and seed) always give the same rig.
    """
    volume = volume or VolumeConfig()
    spread = spread or CalibrationSpread()
    gen = np.random.default_rng(rng)
    outline = volume_outline(volume)
    width, height = SENSOR_WIDTH, SENSOR_HEIGHT
    margin_px = fit_margin * height
    cameras: list[CameraConfig] = []
    counts = split_count(n_cameras, [ring.count for ring in rings])
    for ring_index, (ring, count) in enumerate(zip(rings, counts, strict=True)):
        if count == 0:
            continue
        rotations, translations = ring_layout(
            ring, count, stagger=ring_index / len(rings), spread=spread, rng=gen
        )
        intrinsics = [_draw_intrinsics(spread, width, height, gen) for _ in range(count)]
        # one lens per ring: the longest with which every camera of the ring fits the volume
        nominal_px = min(
            max_focal_to_fit(
                outline @ R.T + t,
                intr.dist,
                (intr.cx, intr.cy),
                (width, height),
                intr.aspect,
                margin_px,
            )
            / intr.focal_factor
            for R, t, intr in zip(rotations, translations, intrinsics, strict=True)
        )
        lens_mm = math.floor(nominal_px * PIXEL_PITCH_MM * 10.0) / 10.0
        if lens_mm <= 0:
            raise LayoutError(f"ring at {ring.height} m: the volume does not fit any lens")
        for R, t, intr in zip(rotations, translations, intrinsics, strict=True):
            index = len(cameras)
            fx = lens_mm / PIXEL_PITCH_MM * intr.focal_factor
            K = (
                (round(fx, 3), 0.0, round(intr.cx, 3)),
                (0.0, round(fx * intr.aspect, 3), round(intr.cy, 3)),
                (0.0, 0.0, 1.0),
            )
            cameras.append(
                CameraConfig(
                    id=f"cam{index:02d}",
                    backend="sim",
                    serial=f"SIM-{index:04d}",
                    model=f'sim 2/3" {width}x{height}, {lens_mm:.1f} mm lens',
                    width=width,
                    height=height,
                    K=K,
                    dist=intr.dist,
                    R=_rounded_rows(R, 10),
                    t=_rounded_vector(t, 6),
                )
            )
    return RigConfig(
        name=name or f"sim-{n_cameras}",
        volume=volume,
        actor=ActorConfig(facing=(0.0, 1.0, 0.0)),
        cameras=tuple(cameras),
        trigger=TriggerConfig(source="software", fps=fps),
    )


def _rounded_vector(v: np.ndarray, digits: int) -> tuple[float, float, float]:
    x, y, z = (round(float(c), digits) + 0.0 for c in v)  # + 0.0 turns -0.0 into 0.0
    return (x, y, z)


def _rounded_rows(
    m: np.ndarray, digits: int
) -> tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]:
    a, b, c = (_rounded_vector(row, digits) for row in m)
    return (a, b, c)
