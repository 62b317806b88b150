"""Photo-consistency refinement: space carving on the hull's surface voxels.

A visual hull cannot see concavities no silhouette reveals: it webs the crotch and the
armpits. Those web voxels are empty space, so the cameras that see one actually look
through it at different surfaces behind (the two inner thighs, the arm and the flank) and
disagree on its colour, while a voxel on the body's surface looks the same from every
camera that sees it (Lambertian studio light). Space carving (Kutulakos & Seitz 2000)
removes surface voxels whose colours disagree, exposes the voxels behind, and repeats.

Per round, the current solid's boundary faces form a mesh for exact visibility (open3d
ray casting): a camera sees a surface voxel when the segment from just outside the voxel
to the camera centre crosses no boundary face and the voxel faces the camera. Colours are
sampled (bilinear, lightly blurred images) where the voxel meets the surface; the score is
the per-channel RMS spread of the samples after dropping the one farthest from the mean (a
single wrong visibility call must not condemn a voxel), averaged over the surface voxels
around it (a web is an extended patch of disagreement, a texture edge an isolated one).
Carving stops after ``max_rounds``, when a round carves nothing, and never goes deeper
than ``max_depth`` below the hull surface, so a miscalibrated camera cannot eat the body.

Measured (512x272 views): on a textured box with a 6 cm dent no silhouette can see, every
carved voxel is empty space and the dent's error drops from 4.8 to 4.3 cm (the deeper
layers are seen by too few cameras). On the simulated body the remaining webs (crotch in a
squat, a sliver under the armpit) lie in creases seen by few cameras at 1.3 cm per pixel,
and the carving barely changes them; what separated the limbs there was the silhouettes'
sharp per-pixel decision (``silhouette.py``), not this stage.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Annotated

import cv2
import numpy as np
import open3d as o3d
import pydantic.dataclasses
from pydantic import Field, NonNegativeFloat, NonNegativeInt, PositiveFloat, PositiveInt
from scipy import ndimage

from stc_service.reconstruction.calib import CameraCalib
from stc_service.reconstruction.hull import VoxelField
from stc_service.reconstruction.sampling import bilinear


@pydantic.dataclasses.dataclass(frozen=True)
class RefineParams:
    """Space-carving settings.

    colour_threshold : RMS colour spread per channel (8-bit grey levels), averaged over the
        surface around a voxel, above which it is carved
    min_views : cameras that must see a voxel before it may be carved, >= 2
    max_view_angle_deg : a camera sees a voxel only within this angle of its normal
    max_depth : deepest carving below the hull surface, metres
    max_rounds : carving rounds (each exposes one more layer)
    blur_sigma_px : image blur before sampling colours, >= 0 (0: none)
    silhouette_margin_px : colour samples this close to a view's outline are not used
        (they mix the person with the background)
    smoothing_window : the spread is averaged over this many voxels (a cube) of surface
    """

    colour_threshold: PositiveFloat = 7.0
    smoothing_window: PositiveInt = 5
    min_views: Annotated[int, Field(ge=2)] = 3
    max_view_angle_deg: Annotated[float, Field(gt=0, lt=90)] = 60.0
    max_depth: NonNegativeFloat = 0.08
    max_rounds: NonNegativeInt = 10
    blur_sigma_px: NonNegativeFloat = 0.7
    silhouette_margin_px: float = 1.0


@dataclass(frozen=True)
class ColourView:
    """One camera's image for photo-consistency.

    camera : the calibration
    image : (H, W, 3) float32, blurred RGB grey levels
    signed_distance : (H, W) float32, pixels to the silhouette outline (> 0 inside)
    """

    camera: CameraCalib
    image: np.ndarray
    signed_distance: np.ndarray


@dataclass
class CarveResult:
    """solid : (nx, ny, nz) bool, the carved occupancy; stats : counts per run."""

    solid: np.ndarray
    carved: np.ndarray
    stats: dict[str, float]


def colour_views(
    cameras: Sequence[CameraCalib],
    images: Mapping[str, np.ndarray],
    signed_distances: Mapping[str, np.ndarray],
    blur_sigma_px: float,
) -> list[ColourView]:
    """Blurred float images of the cameras that have one: -> list of :class:`ColourView`."""
    views = []
    for cam in cameras:
        if cam.id not in images or cam.id not in signed_distances:
            continue
        image = np.asarray(images[cam.id])
        rgb = np.repeat(image[:, :, None], 3, axis=2) if image.ndim == 2 else image
        rgb = rgb.astype(np.float32)
        if blur_sigma_px > 0:
            rgb = cv2.GaussianBlur(rgb, (0, 0), sigmaX=blur_sigma_px, sigmaY=blur_sigma_px)
        views.append(ColourView(cam, rgb, signed_distances[cam.id]))
    return views


_NEIGHBOURS = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.intp
)


def boundary_faces(
    solid: np.ndarray, corner: np.ndarray, size: float
) -> tuple[np.ndarray, np.ndarray]:
    """The faces between solid and empty voxels as triangles (2 per face).

    solid : (nx, ny, nz) bool; corner : (3,) world position of the grid's lower corner
    returns : vertices (4 M, 3) float32, triangles (2 M, 3) uint32
    """
    padded = np.pad(solid, 1)
    quads = []
    for axis in range(3):
        for sign in (1, -1):
            shifted = np.roll(padded, -sign, axis=axis)
            face = padded & ~shifted
            idx = np.argwhere(face[1:-1, 1:-1, 1:-1]).astype(np.float32)
            if len(idx) == 0:
                continue
            centre = idx + 0.5
            centre[:, axis] += 0.5 * sign
            u, v = [a for a in range(3) if a != axis]
            corners = np.repeat(centre[:, None, :], 4, axis=1)
            for k, (du, dv) in enumerate(((-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5))):
                corners[:, k, u] += du
                corners[:, k, v] += dv
            quads.append(corners)
    if not quads:
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint32)
    vertices = (np.concatenate(quads).reshape(-1, 3) * size + corner).astype(np.float32)
    base = np.arange(0, len(vertices), 4, dtype=np.uint32)[:, None]
    triangles = np.concatenate([base + [0, 1, 2], base + [0, 2, 3]]).astype(np.uint32)
    return vertices, triangles


def _surface_voxels(solid: np.ndarray) -> np.ndarray:
    structure = ndimage.generate_binary_structure(3, 1)
    interior = ndimage.binary_erosion(solid, structure=structure, border_value=0)
    return solid & ~interior


def _normals(solid: np.ndarray, index: np.ndarray) -> np.ndarray:
    """Outward normals (N, 3) at voxel indices, from the smoothed occupancy's gradient."""
    smooth = ndimage.gaussian_filter(solid.astype(np.float32), sigma=1.0)
    grads = np.stack([np.gradient(smooth, axis=a)[tuple(index.T)] for a in range(3)], axis=1)
    length = np.linalg.norm(grads, axis=1, keepdims=True)
    return -grads / np.maximum(length, 1e-9)


def photo_scores(
    solid: np.ndarray,
    corner: np.ndarray,
    size: float,
    index: np.ndarray,
    depth_below_surface: np.ndarray,
    views: Sequence[ColourView],
    params: RefineParams,
) -> tuple[np.ndarray, np.ndarray]:
    """Colour disagreement of surface voxels between the cameras that see them.

    index : (N, 3) int voxel indices
    depth_below_surface : (N,) float, metres from each voxel centre out to the surface
        (colours are sampled there, on the surface, not at the centre)
    returns : score (N,) float32, RMS grey levels per channel (NaN where fewer than three
        cameras see the voxel), views_seen (N,) int
    """
    n = len(index)
    centres = (corner + (index + 0.5) * size).astype(np.float32)
    normals = _normals(solid, index).astype(np.float32)
    on_surface = centres + normals * depth_below_surface.astype(np.float32)[:, None]
    vertices, triangles = boundary_faces(solid, corner, size)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor.from_numpy(vertices), o3d.core.Tensor.from_numpy(triangles))
    cos_max = np.float32(np.cos(np.radians(params.max_view_angle_deg)))
    colours = np.full((len(views), n, 3), np.nan, dtype=np.float32)
    for row, view in enumerate(views):
        to_cam = view.camera.center.astype(np.float32) - centres
        dist = np.linalg.norm(to_cam, axis=1)
        sel = np.flatnonzero(np.einsum("ij,ij->i", to_cam, normals) > cos_max * dist)
        if len(sel) == 0:
            continue
        uv, _, valid = view.camera.project(on_surface[sel])
        sel, uv = sel[valid], uv[valid]
        inner = bilinear(view.signed_distance, uv) > params.silhouette_margin_px
        sel, uv = sel[inner], uv[inner]
        if len(sel) == 0:
            continue
        direction = to_cam[sel]
        # start just outside the voxel's own cube (half-diagonal 0.87 voxel)
        offset = np.float32(0.9 * size) / dist[sel]
        origin = centres[sel] + direction * offset[:, None]
        rays = np.concatenate([origin, direction * (1.0 - offset)[:, None]], axis=1)
        blocked = scene.test_occlusions(
            o3d.core.Tensor.from_numpy(rays), tnear=0.0, tfar=1.0
        ).numpy()
        seen = ~blocked.astype(bool)
        colours[row, sel[seen]] = bilinear(view.image, uv[seen])
    return colour_spread(colours), np.isfinite(colours[:, :, 0]).sum(axis=0)


def colour_spread(colours: np.ndarray) -> np.ndarray:
    """Per-channel RMS spread of each point's samples, the one farthest from the mean
    dropped (a single wrong visibility call must not condemn a voxel).

    colours : (V, N, 3) float, NaN where view V does not see point N
    returns : (N,) float32, NaN where fewer than three views see the point
    """
    seen = np.isfinite(colours[:, :, 0])
    count = seen.sum(axis=0)
    filled = np.where(seen[:, :, None], colours, 0.0)
    mean = filled.sum(axis=0) / np.maximum(count, 1)[:, None]
    d2 = np.where(seen, ((filled - mean) ** 2).sum(axis=2), -1.0)
    keep = seen.copy()
    keep[d2.argmax(axis=0), np.arange(colours.shape[1])] = False
    kept = np.maximum(count - 1, 1)
    filled = np.where(keep[:, :, None], colours, 0.0)
    mean = filled.sum(axis=0) / kept[:, None]
    d2 = np.where(keep, ((filled - mean) ** 2).sum(axis=2), 0.0)
    rms = np.sqrt(d2.sum(axis=0) / (3.0 * kept))
    return np.where(count >= 3, rms, np.nan).astype(np.float32)


def smooth_over_surface(scores: np.ndarray, known: np.ndarray, window: int) -> np.ndarray:
    """Mean of the known scores in a cube of ``window`` voxels around every voxel.

    scores : (nx, ny, nz) float32, known : (nx, ny, nz) bool -> (nx, ny, nz) float32
    (NaN where no known score is near)
    """
    values = np.where(known, scores, 0.0).astype(np.float32)
    total = ndimage.uniform_filter(values, size=window, mode="constant")
    count = ndimage.uniform_filter(known.astype(np.float32), size=window, mode="constant")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / count, np.nan).astype(np.float32)


def space_carve(
    hull: VoxelField, views: Sequence[ColourView], params: RefineParams | None = None
) -> CarveResult:
    """Carve photo-inconsistent voxels from the hull's surface, layer by layer.

    A voxel is carved when the colour spread, averaged over the surface voxels around it
    (``smoothing_window``), exceeds ``colour_threshold``: a web is an extended patch of
    disagreement, a texture edge on the true surface an isolated one.

    returns : the carved solid on the hull's grid, the carved voxels, and statistics
    """
    params = params or RefineParams()
    size = hull.voxel_size
    solid = hull.inside().copy()
    carvable = ndimage.distance_transform_edt(solid) * size <= params.max_depth
    below = np.clip(hull.values, 0.0, size)
    carved = np.zeros_like(solid)
    scores = np.zeros(solid.shape, dtype=np.float32)
    known = np.zeros(solid.shape, dtype=bool)
    window = max(1, int(params.smoothing_window))
    rounds = tested = 0
    candidates = _surface_voxels(solid)
    for rounds in range(1, params.max_rounds + 1):
        index = np.argwhere(candidates & carvable)
        if len(index) == 0:
            rounds -= 1
            break
        score, seen = photo_scores(
            solid, hull.corner, size, index, below[tuple(index.T)], views, params
        )
        tested += len(index)
        at = tuple(index.T)
        trusted = (seen >= params.min_views) & np.isfinite(score)
        known[at] = trusted
        scores[at] = np.where(trusted, score, 0.0)
        smoothed = smooth_over_surface(scores, known & solid, window)[at]
        bad = trusted & (smoothed > params.colour_threshold)
        if not bad.any():
            break
        remove = index[bad]
        solid[tuple(remove.T)] = False
        carved[tuple(remove.T)] = True
        known[tuple(remove.T)] = False
        # the voxels exposed by the carving: their surface is the carved voxel's face
        exposed = ndimage.binary_dilation(carved) & solid
        below[exposed] = 0.5 * size
        candidates = _surface_voxels(solid) & ndimage.binary_dilation(carved, iterations=2)
    return CarveResult(
        solid=solid,
        carved=carved,
        stats={
            "carve_rounds": float(rounds),
            "carved_voxels": float(carved.sum()),
            "carve_tested_voxels": float(tested),
        },
    )


def carved_field(hull: VoxelField, result: CarveResult) -> VoxelField:
    """The hull field with the carved region cut out: min(hull, signed distance to carved).

    Away from carved voxels the hull's sub-voxel field is kept as is.
    """
    if not result.carved.any():
        return hull
    size = hull.voxel_size
    inside_carved = ndimage.distance_transform_edt(result.carved)
    outside_carved = ndimage.distance_transform_edt(~result.carved)
    # > 0 away from the carved region, < 0 inside it; the boundary half-way between voxels
    to_carved = np.where(result.carved, 0.5 - inside_carved, outside_carved - 0.5) * size
    values = np.minimum(hull.values, to_carved.astype(np.float32))
    return VoxelField(
        corner=hull.corner,
        voxel_size=size,
        values=values,
        exact=hull.exact,
        stats={**hull.stats, **result.stats},
    )
