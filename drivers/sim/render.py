"""CPU ray-cast renderer: every sim camera films a textured, lit person in the studio.

Per camera, the ray of every pixel is computed once *through the lens distortion* (the pixel
grid is undistorted with the calibration's K and dist), so a world point projected with
``cv2.projectPoints(X, rvec(R), t, K, dist)`` lands on the pixel whose ray sees it. The empty
studio is cast once per camera and cached (colour and depth per pixel). Per frame only the
person is cast, with open3d's multithreaded ``RaycastingScene``, and only for the pixels whose
ray can reach the person (those inside the person's bounding box seen from that camera),
all cameras in one call. The person's soft shadow on the floor comes from a floor shadow map:
shadow rays from a grid of floor points toward jittered light directions, cast once per frame
and looked up by every camera. Sensor noise is Gaussian, seeded from (seed, camera, frame).

Pixel convention (OpenCV): pixel (row i, column j) is the square centred on image point
(u, v) = (j, i).
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import cv2
import numpy as np
import open3d as o3d

from drivers.config import CameraConfig
from drivers.sim.appearance import CameraResponse
from drivers.sim.studio import Studio, Surface
from drivers.sim.texture import PersonTexture

_FRAME_STREAM = 0
_CLEAN_PLATE_STREAM = 1
_UNDISTORT_FAST = (cv2.TERM_CRITERIA_COUNT, 10, 0.0)
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-10)
_UNDISTORT_TOLERANCE_PX = 1e-4
_MIN_DEPTH = 1e-3
"""Points closer than this (m) in front of a camera make its bounding-box cull give up."""
_MAX_SHADOW_CELLS = 1_000_000
_BOX_EPS = 1e-5
"""Slack (normalised image units, ~0.01 px at full resolution) of the bounding-box cull."""
_MIN_SHADOW_LIGHT_Z = 0.05
"""Lights closer to the horizon (direction z) cast no floor shadow map (it would be huge)."""


class RenderError(ValueError):
    """Bad input to the renderer (mesh arrays, camera ids, frame index)."""


@dataclass(frozen=True)
class SurfaceMesh:
    """A triangle mesh with 3D texture coordinates and a material per vertex.

    vertices : (V, 3) float32, world metres
    faces : (F, 3) int32, indices into vertices
    texcoords : (V, 3) float32, where the procedural texture is evaluated (e.g. rest pose)
    material : (V,) uint8, ``drivers.sim.texture.Material`` codes
    """

    vertices: np.ndarray
    faces: np.ndarray
    texcoords: np.ndarray
    material: np.ndarray

    def __post_init__(self) -> None:
        vertices = np.ascontiguousarray(self.vertices, dtype=np.float32)
        faces = np.ascontiguousarray(self.faces, dtype=np.int32)
        texcoords = np.ascontiguousarray(self.texcoords, dtype=np.float32)
        material = np.ascontiguousarray(self.material, dtype=np.uint8)
        n = len(vertices)
        if vertices.ndim != 2 or vertices.shape[1] != 3:
            raise RenderError(f"SurfaceMesh.vertices must be (V, 3), got {vertices.shape}")
        if faces.ndim != 2 or faces.shape[1] != 3:
            raise RenderError(f"SurfaceMesh.faces must be (F, 3), got {faces.shape}")
        if texcoords.shape != (n, 3):
            raise RenderError(f"SurfaceMesh.texcoords must be ({n}, 3), got {texcoords.shape}")
        if material.shape != (n,):
            raise RenderError(f"SurfaceMesh.material must be ({n},), got {material.shape}")
        if faces.size and (faces.min() < 0 or faces.max() >= n):
            raise RenderError(f"SurfaceMesh.faces index outside [0, {n}) vertices")
        if not np.isfinite(vertices).all():
            raise RenderError("SurfaceMesh.vertices contain NaN or inf")
        object.__setattr__(self, "vertices", vertices)
        object.__setattr__(self, "faces", faces)
        object.__setattr__(self, "texcoords", texcoords)
        object.__setattr__(self, "material", material)

    @classmethod
    def empty(cls) -> SurfaceMesh:
        """No person: renders the empty studio."""
        return cls(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))

    @classmethod
    def concatenate(cls, meshes: Sequence[SurfaceMesh]) -> SurfaceMesh:
        """One mesh made of several (faces re-indexed)."""
        offsets = np.cumsum([0] + [len(m.vertices) for m in meshes])
        return cls(
            np.concatenate([m.vertices for m in meshes]),
            np.concatenate([m.faces + off for m, off in zip(meshes, offsets, strict=False)]),
            np.concatenate([m.texcoords for m in meshes]),
            np.concatenate([m.material for m in meshes]),
        )


@dataclass
class RenderTimings:
    """Seconds spent per stage by the last ``render`` call (setup: cumulative, one-time)."""

    setup: float = 0.0
    """Pixel rays through the distortion and the empty studio, per camera, on first use."""
    rays: float = 0.0
    """Choosing the pixels that can see the person and building their rays."""
    cast: float = 0.0
    """Building the person's BVH, casting camera rays and floor shadow rays."""
    shading: float = 0.0
    """Texture, lighting, shadow look-up and compositing."""
    noise: float = 0.0
    """Sensor noise, vignetting and quantisation to uint8."""


@dataclass(frozen=True)
class _CameraView:
    """Everything cached for one camera; pixels are flattened row-major, P = H * W.

    normalized : (P, 2) float32, undistorted normalised image coordinates (x/z, y/z)
    background : (P, 3) uint8, the lit empty studio (no noise)
    depth : (P,) float32, metres along the unit ray to the studio surface
    floor : (P,) bool, the pixel sees the floor
    gain : (P,) float32 or None, vignetting factor
    """

    index: int
    width: int
    height: int
    center: np.ndarray
    R: np.ndarray
    t: np.ndarray
    normalized: np.ndarray
    background: np.ndarray
    depth: np.ndarray
    floor: np.ndarray
    gain: np.ndarray | None

    def directions(self, pixels: np.ndarray) -> np.ndarray:
        """Unit world ray directions of flat pixel indices (N,) -> (N, 3) float32."""
        xy = self.normalized[pixels]
        d_cam = np.column_stack([xy, np.ones(len(xy), dtype=np.float32)])
        d_world = d_cam @ self.R.astype(np.float32)  # R^T d for each row
        return d_world / np.linalg.norm(d_world, axis=1, keepdims=True)

    def pixels_seeing(self, points: np.ndarray) -> np.ndarray:
        """Flat pixel indices whose ray may hit the convex hull of ``points`` (N, 3)."""
        cam = points @ self.R.T + self.t
        if len(cam) == 0:
            return np.zeros(0, dtype=np.intp)
        if cam[:, 2].min() < _MIN_DEPTH:
            return np.arange(self.width * self.height)
        xy = cam[:, :2] / cam[:, 2:3]
        # the box in undistorted normalised coordinates bounds the hull exactly (a pinhole
        # maps convex sets to convex sets); the distortion is already in `normalized`
        lo = xy.min(axis=0) - _BOX_EPS
        hi = xy.max(axis=0) + _BOX_EPS
        n = self.normalized
        inside = (n[:, 0] >= lo[0]) & (n[:, 0] <= hi[0]) & (n[:, 1] >= lo[1]) & (n[:, 1] <= hi[1])
        return np.flatnonzero(inside)


@dataclass(frozen=True)
class _FloorShadow:
    """Brightness of the floor relative to unshadowed, on a grid of floor cells.

    ratio : (ny, nx, 3) float32, at the cell corners (x0 + j cell, y0 + i cell)
    needed : (ny, nx) bool, the bilinear patch from corner (i, j) touches some shadow
    """

    x0: float
    y0: float
    cell: float
    ratio: np.ndarray
    needed: np.ndarray

    @classmethod
    def from_ratio(
        cls, x0: float, y0: float, cell: float, ratio: np.ndarray
    ) -> _FloorShadow | None:
        """The map cut to its shadowed cells plus a border of ones; None if no shadow."""
        shadowed = np.any(ratio < 1.0 - 1e-5, axis=2)
        rows = np.flatnonzero(shadowed.any(axis=1))
        cols = np.flatnonzero(shadowed.any(axis=0))
        if len(rows) == 0:
            return None
        ny, nx = shadowed.shape
        r0, r1 = max(rows[0] - 1, 0), min(rows[-1] + 2, ny)
        c0, c1 = max(cols[0] - 1, 0), min(cols[-1] + 2, nx)
        shadowed = shadowed[r0:r1, c0:c1]
        needed = shadowed.copy()
        needed[:-1] |= shadowed[1:]
        needed[:, :-1] |= needed[:, 1:].copy()
        return cls(
            x0 + c0 * cell,
            y0 + r0 * cell,
            cell,
            np.ascontiguousarray(ratio[r0:r1, c0:c1]),
            needed,
        )

    def corners(self) -> np.ndarray:
        """The grid's rectangle on the floor: (4, 3) float64."""
        ny, nx = self.ratio.shape[:2]
        x1 = self.x0 + (nx - 1) * self.cell
        y1 = self.y0 + (ny - 1) * self.cell
        return np.array([[self.x0, self.y0, 0], [x1, self.y0, 0], [x1, y1, 0], [self.x0, y1, 0]])

    def lookup(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The shadowed ones of floor points (N, 2) and their bilinear ratio.

        returns : indices (M,) into xy, ratio (M, 3) float32 (< 1 somewhere on each patch)
        The grid's outer cells are unshadowed, so points outside it are clamped to ones.
        """
        ny, nx = self.ratio.shape[:2]
        col = np.clip((xy[:, 0] - self.x0) / self.cell, 0.0, nx - 1.000001)
        row = np.clip((xy[:, 1] - self.y0) / self.cell, 0.0, ny - 1.000001)
        c0, r0 = col.astype(np.intp), row.astype(np.intp)
        base = r0 * nx + c0
        inside = np.flatnonzero(self.needed.ravel()[base])
        base = base[inside]
        fc = (col[inside] - c0[inside]).astype(np.float32)[:, None]
        fr = (row[inside] - r0[inside]).astype(np.float32)[:, None]
        flat = self.ratio.reshape(-1, 3)
        top = flat[base] + fc * (flat[base + 1] - flat[base])
        bottom = flat[base + nx] + fc * (flat[base + nx + 1] - flat[base + nx])
        return inside, top + fr * (bottom - top)


@dataclass
class _Person:
    """The person mesh prepared for one frame."""

    mesh: SurfaceMesh
    scene: o3d.t.geometry.RaycastingScene
    vertex_normals: np.ndarray = field(repr=False)


class Renderer:
    """Renders a :class:`SurfaceMesh` in the studio for a set of calibrated cameras.

    cameras : the cameras' calibrations (K, dist, R, t, width, height)
    studio : the empty studio and its lights (default: ``Studio()``)
    seed : seeds the sensor noise together with the camera index and the frame index
    noise_sigma : Gaussian sensor noise, 8-bit grey levels, >= 0
    vignetting : relative darkening at the image corners, in [0, 1)
    texture : the person's clothes and skin (default: ``PersonTexture()``)
    responses : per camera (same order), gain, white balance and noise; None = every camera
        neutral with ``noise_sigma``
    """

    def __init__(
        self,
        cameras: Sequence[CameraConfig],
        studio: Studio | None = None,
        *,
        seed: int = 0,
        noise_sigma: float = 2.0,
        vignetting: float = 0.0,
        texture: PersonTexture | None = None,
        responses: Sequence[CameraResponse] | None = None,
    ) -> None:
        if not cameras:
            raise RenderError("Renderer needs at least one camera")
        if noise_sigma < 0 or not 0.0 <= vignetting < 1.0:
            raise RenderError("noise_sigma must be >= 0 and vignetting in [0, 1)")
        if seed < 0:
            raise RenderError(f"seed must be >= 0, got {seed}")
        self.cameras = tuple(cameras)
        self.studio = studio if studio is not None else Studio()
        self.texture = texture if texture is not None else PersonTexture()
        self.seed = seed
        self.noise_sigma = float(noise_sigma)
        self.vignetting = float(vignetting)
        if responses is not None and len(responses) != len(self.cameras):
            raise RenderError(f"{len(responses)} camera responses for {len(self.cameras)} cameras")
        self.responses = tuple(responses) if responses is not None else None
        self._index = {cam.id: k for k, cam in enumerate(self.cameras)}
        if len(self._index) != len(self.cameras):
            raise RenderError("camera ids must be unique")
        for cam in self.cameras:
            self.studio.check_inside(cam.id, cam.center)
        self._views: dict[int, _CameraView] = {}
        self._lock = threading.Lock()
        self.timings = RenderTimings()

    @property
    def camera_ids(self) -> tuple[str, ...]:
        return tuple(cam.id for cam in self.cameras)

    # --- public verbs ------------------------------------------------------------------
    def render(
        self,
        mesh: SurfaceMesh,
        frame_index: int,
        camera_ids: Sequence[str] | None = None,
        shutter_open: SurfaceMesh | None = None,
    ) -> dict[str, np.ndarray]:
        """RGB images of the person: camera id -> (H, W, 3) uint8."""
        images, _ = self.render_with_masks(mesh, frame_index, camera_ids, shutter_open)
        return images

    def render_with_masks(
        self,
        mesh: SurfaceMesh,
        frame_index: int,
        camera_ids: Sequence[str] | None = None,
        shutter_open: SurfaceMesh | None = None,
    ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """Images and the person's true silhouettes.

        shutter_open : the person when the shutter opened (same topology as ``mesh``, the
            pose at shutter close); the image is the mean of both: mild motion blur. The
            true silhouette is the union of both poses' (every pixel the person touched).
        returns : images, camera id -> (H, W, 3) uint8; masks, camera id -> (H, W) bool
        """
        if frame_index < 0:
            raise RenderError(f"frame_index must be >= 0, got {frame_index}")
        material_count = len(self.texture.looks)
        if mesh.material.size and int(mesh.material.max()) >= material_count:
            raise RenderError(
                f"SurfaceMesh.material code {int(mesh.material.max())} has no look; "
                f"PersonTexture defines {material_count} materials"
            )
        views = self._views_of(self._indices(camera_ids))
        timings = RenderTimings(setup=self.timings.setup)
        exposures = [self._film_person(mesh, views, timings)]
        if shutter_open is not None:
            exposures.append(self._film_person(shutter_open, views, timings))

        images: dict[str, np.ndarray] = {}
        masks: dict[str, np.ndarray] = {}
        for k, view in enumerate(views):  # one camera at a time: one float image in memory
            start = time.perf_counter()
            camera_id = self.cameras[view.index].id
            mask = np.zeros(view.width * view.height, dtype=bool)
            image = np.zeros((view.width * view.height, 3), dtype=np.float32)
            for seen, shadow in exposures:
                part = view.background.astype(np.float32)
                if shadow is not None:
                    _apply_shadow(view, shadow, part)
                if seen:
                    pixels, colours = seen[k]
                    mask[pixels] = True
                    part[pixels] = colours
                image += part
            image *= np.float32(1.0 / len(exposures))
            masks[camera_id] = mask.reshape(view.height, view.width)
            middle = time.perf_counter()
            images[camera_id] = self._expose(view, image, _FRAME_STREAM, frame_index)
            timings.shading += middle - start
            timings.noise += time.perf_counter() - middle
        self.timings = timings
        return images, masks

    def clean_plate(self, camera_id: str, index: int = 0) -> np.ndarray:
        """The empty studio seen by one camera, with its own noise draw: (H, W, 3) uint8."""
        if index < 0:
            raise RenderError(f"clean plate index must be >= 0, got {index}")
        (k,) = self._indices([camera_id])
        (view,) = self._views_of([k])
        return self._expose(view, view.background.astype(np.float32), _CLEAN_PLATE_STREAM, index)

    def pixel_rays(self, camera_id: str) -> tuple[np.ndarray, np.ndarray]:
        """The rays this renderer casts for a camera.

        returns : origin (3,) float64 (the camera centre), directions (H, W, 3) float32 unit
        """
        (k,) = self._indices([camera_id])
        (view,) = self._views_of([k])
        dirs = view.directions(np.arange(view.width * view.height))
        return view.center.copy(), dirs.reshape(view.height, view.width, 3)

    # --- internals ---------------------------------------------------------------------
    def _indices(self, camera_ids: Sequence[str] | None) -> list[int]:
        if camera_ids is None:
            return list(range(len(self.cameras)))
        unknown = [cid for cid in camera_ids if cid not in self._index]
        if unknown:
            raise RenderError(
                f"unknown camera id(s) {unknown}; this renderer has {list(self._index)}"
            )
        return [self._index[cid] for cid in camera_ids]

    def _views_of(self, indices: Sequence[int]) -> list[_CameraView]:
        """The cached views of cameras, building the missing ones on all cores."""
        with self._lock:
            missing = sorted({k for k in indices if k not in self._views})
            if missing:
                start = time.perf_counter()

                def build(k: int) -> _CameraView:
                    return _build_view(k, self.cameras[k], self.studio, self.vignetting)

                # OpenCV and large numpy operations release the GIL, so threads scale
                with ThreadPoolExecutor(max_workers=min(len(missing), os.cpu_count() or 1)) as pool:
                    for k, view in zip(missing, pool.map(build, missing), strict=True):
                        self._views[k] = view
                self.timings.setup += time.perf_counter() - start
            return [self._views[k] for k in indices]

    def _film_person(
        self, mesh: SurfaceMesh, views: Sequence[_CameraView], timings: RenderTimings
    ) -> tuple[list[tuple[np.ndarray, np.ndarray]], _FloorShadow | None]:
        """Cast the person for every view (one batch) and its floor shadow.

        returns : per view, the flat pixels that see the person (M,) and their colours
        (M, 3) float32 (empty list without a person); the floor shadow map or None
        """
        if len(mesh.faces) == 0:
            return [], None
        start = time.perf_counter()
        person = _prepare_person(mesh)
        pixel_sets = [view.pixels_seeing(mesh.vertices) for view in views]
        rays = _camera_rays(views, pixel_sets)
        timings.rays += time.perf_counter() - start

        start = time.perf_counter()
        hits = _cast(person.scene, rays)
        shadow = self._floor_shadow(person)
        timings.cast += time.perf_counter() - start

        start = time.perf_counter()
        colours = self._shade_person(person, rays, hits)
        timings.shading += time.perf_counter() - start
        start = time.perf_counter()
        seen = []
        offset = 0
        for view, pixels in zip(views, pixel_sets, strict=True):
            block = slice(offset, offset + len(pixels))
            offset += len(pixels)
            in_front = hits["t_hit"][block] < view.depth[pixels]  # misses are inf
            seen.append((pixels[in_front], colours[block][in_front]))
        timings.shading += time.perf_counter() - start
        return seen, shadow

    def _shade_person(
        self, person: _Person, rays: np.ndarray, hits: dict[str, np.ndarray]
    ) -> np.ndarray:
        """Colour (0..255, before noise) of every person ray, 0 for misses: (N, 3) float32."""
        hit = np.isfinite(hits["t_hit"])
        colours = np.zeros((len(rays), 3), dtype=np.float32)
        if not hit.any():
            return colours
        mesh = person.mesh
        tri = mesh.faces[hits["primitive_ids"][hit].astype(np.intp)]
        uv = hits["primitive_uvs"][hit]
        bary = np.column_stack([1.0 - uv[:, 0] - uv[:, 1], uv[:, 0], uv[:, 1]]).astype(np.float32)

        texcoords = np.einsum("nk,nkc->nc", bary, mesh.texcoords[tri])
        material = mesh.material[tri[np.arange(len(tri)), np.argmax(bary, axis=1)]]
        albedo = self.texture.albedo(texcoords, material)

        normals = np.einsum("nk,nkc->nc", bary, person.vertex_normals[tri])
        length = np.linalg.norm(normals, axis=1, keepdims=True)
        geometric = hits["primitive_normals"][hit]
        normals = np.where(length > 1e-6, normals / np.maximum(length, 1e-12), geometric)
        # face the camera: the winding of an arbitrary mesh says nothing about the outside
        view_dir = rays[hit, 3:]
        facing = np.where(np.sum(geometric * view_dir, axis=1) > 0, -1.0, 1.0)
        normals *= facing[:, None].astype(np.float32)

        irradiance = np.full((len(normals), 3), self.studio.ambient, dtype=np.float32)
        points = rays[hit, :3] + hits["t_hit"][hit][:, None] * rays[hit, 3:]
        for light in self.studio.lights:
            cos = np.maximum(normals @ light.vector, 0.0)
            if self.studio.body_shadows:
                cos *= _unoccluded(person, points, normals, light.vector)
            irradiance += cos[:, None] * light.radiance
        colours[hit] = 255.0 * albedo * irradiance
        return colours

    def _floor_shadow(self, person: _Person) -> _FloorShadow | None:
        """Shadow map of the person on the floor, one grid for all cameras."""
        studio = self.studio
        samples = {
            k: light.sample_directions(studio.shadow_samples)
            for k, light in enumerate(studio.lights)
            if light.direction[2] > _MIN_SHADOW_LIGHT_Z  # grazing lights: no floor shadow
        }
        if not samples:
            return None
        corners = _box_corners(person.mesh.vertices)
        corners[:, 2] = np.maximum(corners[:, 2], 0.0)
        footprint = [corners[:, :2]]
        for dirs in samples.values():
            for d in dirs:
                footprint.append(corners[:, :2] - corners[:, 2:3] / d[2] * d[None, :2])
        xy = np.concatenate(footprint)
        lo = np.maximum(xy.min(axis=0), -studio.wall_radius)
        hi = np.minimum(xy.max(axis=0), studio.wall_radius)
        cell = studio.shadow_cell
        area = float(np.prod(hi - lo + 4 * cell))
        if area / cell**2 > _MAX_SHADOW_CELLS:  # a huge shadow (low light): coarser map
            cell = float(np.sqrt(area / _MAX_SHADOW_CELLS))
        lo, hi = lo - 2 * cell, hi + 2 * cell
        nx, ny = (np.ceil((hi - lo) / cell).astype(int) + 1).tolist()
        gx = lo[0] + cell * np.arange(nx)
        gy = lo[1] + cell * np.arange(ny)
        grid = np.stack(np.meshgrid(gx, gy), axis=-1).reshape(-1, 2)
        origins = np.column_stack([grid, np.full(len(grid), 1e-4)]).astype(np.float32)

        visible = np.ones((len(grid), len(studio.lights)), dtype=np.float32)
        for k, dirs in samples.items():
            rays = np.concatenate(
                [np.column_stack([origins, np.broadcast_to(d, origins.shape)]) for d in dirs]
            ).astype(np.float32)
            occluded = person.scene.test_occlusions(_tensor(rays)).numpy()
            visible[:, k] = 1.0 - occluded.reshape(len(dirs), -1).mean(axis=0)
        ratio = studio.floor_shadow_ratio(visible).reshape(ny, nx, 3).astype(np.float32)
        return _FloorShadow.from_ratio(float(lo[0]), float(lo[1]), float(cell), ratio)

    def _expose(self, view: _CameraView, linear: np.ndarray, stream: int, index: int) -> np.ndarray:
        """Vignetting, sensor noise and 8-bit quantisation: (P, 3) float32 -> (H, W, 3) uint8."""
        if view.gain is not None:
            linear *= view.gain[:, None]
        sigma = self.noise_sigma
        if self.responses is not None:
            response = self.responses[view.index]
            linear *= response.factors()
            sigma = response.noise_sigma
        if sigma > 0:
            rng = np.random.default_rng([self.seed, stream, view.index, index])
            noise = rng.standard_normal(linear.shape, dtype=np.float32)
            noise *= np.float32(sigma)
            linear += noise
        np.clip(linear, 0.0, 255.0, out=linear)
        linear += 0.5
        return linear.astype(np.uint8).reshape(view.height, view.width, 3)


def _build_view(index: int, cam: CameraConfig, studio: Studio, vignetting: float) -> _CameraView:
    """Undistorted pixel rays and the empty studio as this camera sees it."""
    width, height = cam.width, cam.height
    cols, rows = np.meshgrid(
        np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64)
    )
    pixels = np.column_stack([cols.ravel(), rows.ravel()]).reshape(-1, 1, 2)
    normalized = _undistort(pixels, cam.K_array, cam.dist_array)
    R = cam.R_array
    center = cam.center
    d_cam = np.column_stack([normalized, np.ones(len(normalized))])
    d_world = d_cam @ R
    d_world /= np.linalg.norm(d_world, axis=1, keepdims=True)
    depth, surface = studio.intersect(center, d_world)
    points = center + depth[:, None].astype(np.float64) * d_world
    radiance = studio.radiance(points, surface)
    background = (np.clip(255.0 * radiance, 0.0, 255.0) + 0.5).astype(np.uint8)
    gain = None
    if vignetting > 0:
        K = cam.K_array
        r2 = ((cols.ravel() - K[0, 2]) / width) ** 2 + ((rows.ravel() - K[1, 2]) / height) ** 2
        gain = (1.0 - vignetting * r2 / 0.5).astype(np.float32)  # 0.5: r2 at a centred corner
    return _CameraView(
        index=index,
        width=width,
        height=height,
        center=center,
        R=R,
        t=cam.t_array,
        normalized=normalized.astype(np.float32),
        background=background,
        depth=depth,
        floor=surface == Surface.FLOOR,
        gain=gain,
    )


def _undistort(pixels: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Undistorted normalised coordinates of pixel points (N, 1, 2) -> (N, 2) float64.

    OpenCV's default of 5 fixed iterations leaves a visible error towards the corners of a
    strongly distorted lens, and its convergence test is slow (it re-projects every
    iteration); so: a fixed number of cheap iterations, one check by re-projection, and
    the convergence-tested iteration only for the points that need it.
    """
    normalized = _undistort_points(pixels, K, dist, _UNDISTORT_FAST)
    error = np.linalg.norm(_distort(normalized, K, dist) - pixels.reshape(-1, 2), axis=1)
    slow = np.flatnonzero(~(error < _UNDISTORT_TOLERANCE_PX))
    if len(slow):
        normalized[slow] = _undistort_points(pixels[slow], K, dist, _UNDISTORT_CRITERIA)
    return normalized


def _distort(normalized: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Pixels of undistorted normalised points (N, 2) -> (N, 2) float64 (OpenCV's model).

    The same as ``cv2.projectPoints`` of (x, y, 1) but many times faster on millions of
    points; the tilted-sensor model (14 coefficients) goes to OpenCV.
    """
    if len(dist) == 14 and np.any(dist[12:]):
        homogeneous = np.column_stack([normalized, np.ones(len(normalized))])
        pixels, _ = cv2.projectPoints(homogeneous, np.zeros(3), np.zeros(3), K, dist)
        return np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    k = np.zeros(12)
    k[: min(len(dist), 12)] = dist[:12]
    k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = k
    x, y = normalized[:, 0], normalized[:, 1]
    r2 = x * x + y * y
    r4 = r2 * r2
    radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xy2 = 2 * x * y
    xd = x * radial + p1 * xy2 + p2 * (r2 + 2 * x * x) + s1 * r2 + s2 * r4
    yd = y * radial + p1 * (r2 + 2 * y * y) + p2 * xy2 + s3 * r2 + s4 * r4
    # like cv2.projectPoints and cv2.undistortPoints, the skew K[0, 1] is ignored
    return np.column_stack([K[0, 0] * xd + K[0, 2], K[1, 1] * yd + K[1, 2]])


def _undistort_points(
    pixels: np.ndarray, K: np.ndarray, dist: np.ndarray, criteria: tuple[int, int, float]
) -> np.ndarray:
    iterate = getattr(cv2, "undistortPointsIter", None)  # OpenCV 4.x
    if iterate is not None:
        out = iterate(pixels, K, dist, None, None, criteria)
    else:  # OpenCV 5 folded the criteria into undistortPoints
        out = cv2.undistortPoints(pixels, K, dist, None, None, None, criteria)
    return np.asarray(out, dtype=np.float64).reshape(-1, 2)


def _tensor(array: np.ndarray) -> o3d.core.Tensor:
    """An open3d tensor sharing the memory of a C-contiguous copy of ``array``."""
    return o3d.core.Tensor.from_numpy(np.ascontiguousarray(array))


def _prepare_person(mesh: SurfaceMesh) -> _Person:
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(_tensor(mesh.vertices), _tensor(mesh.faces.astype(np.uint32)))
    return _Person(mesh=mesh, scene=scene, vertex_normals=_vertex_normals(mesh))


def _vertex_normals(mesh: SurfaceMesh) -> np.ndarray:
    """Area-weighted vertex normals (V, 3) float32 (unnormalised where degenerate)."""
    v = mesh.vertices[mesh.faces]
    face_normals = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])  # length = 2 x area
    index = mesh.faces.ravel()
    n = len(mesh.vertices)
    summed = np.stack(
        [np.bincount(index, np.repeat(face_normals[:, c], 3), minlength=n) for c in range(3)],
        axis=1,
    )
    length = np.linalg.norm(summed, axis=1, keepdims=True)
    return (summed / np.maximum(length, 1e-20)).astype(np.float32)


def _unoccluded(
    person: _Person, points: np.ndarray, normals: np.ndarray, direction: np.ndarray
) -> np.ndarray:
    """1 where a surface point (N, 3) sees a distant light along ``direction``, else 0."""
    lit = np.flatnonzero(normals @ direction > 0)
    out = np.zeros(len(points), dtype=np.float32)
    if len(lit) == 0:
        return out
    rays = np.empty((len(lit), 6), dtype=np.float32)
    rays[:, :3] = points[lit] + 2e-3 * normals[lit]  # off the surface: no self-hit
    rays[:, 3:] = direction
    occluded = person.scene.test_occlusions(_tensor(rays)).numpy()
    out[lit] = 1.0 - occluded.astype(np.float32)
    return out


def _camera_rays(views: Sequence[_CameraView], pixel_sets: Sequence[np.ndarray]) -> np.ndarray:
    """Rays [origin, unit direction] of the chosen pixels of every camera: (N, 6) float32."""
    blocks = []
    for view, pixels in zip(views, pixel_sets, strict=True):
        block = np.empty((len(pixels), 6), dtype=np.float32)
        block[:, :3] = view.center
        block[:, 3:] = view.directions(pixels)
        blocks.append(block)
    return np.concatenate(blocks) if blocks else np.zeros((0, 6), np.float32)


def _cast(scene: o3d.t.geometry.RaycastingScene, rays: np.ndarray) -> dict[str, np.ndarray]:
    if len(rays) == 0:
        return {
            "t_hit": np.zeros(0, np.float32),
            "primitive_ids": np.zeros(0, np.uint32),
            "primitive_uvs": np.zeros((0, 2), np.float32),
            "primitive_normals": np.zeros((0, 3), np.float32),
        }
    result = scene.cast_rays(_tensor(rays))
    keys = ("t_hit", "primitive_ids", "primitive_uvs", "primitive_normals")
    return {key: result[key].numpy() for key in keys}


def _apply_shadow(view: _CameraView, shadow: _FloorShadow, image: np.ndarray) -> None:
    """Darken the floor pixels inside the shadow map (image (P, 3) float32, in place)."""
    candidates = view.pixels_seeing(shadow.corners())
    candidates = candidates[view.floor[candidates]]
    if len(candidates) == 0:
        return
    # the floor point of a pixel: where its (unnormalised) ray meets z = 0
    xy = view.normalized[candidates]
    rays = xy @ view.R[:2].astype(np.float32) + view.R[2].astype(np.float32)
    center = view.center.astype(np.float32)
    floor_xy = center[:2] - (center[2] / rays[:, 2])[:, None] * rays[:, :2]
    shadowed, ratio = shadow.lookup(floor_xy)
    image[candidates[shadowed]] *= ratio


def _box_corners(points: np.ndarray) -> np.ndarray:
    """The 8 corners of the axis-aligned bounding box of points (N, 3): (8, 3) float64."""
    lo, hi = points.min(axis=0).astype(np.float64), points.max(axis=0).astype(np.float64)
    return np.array(
        [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )
