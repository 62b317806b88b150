"""A quick skeleton of one frame set, for the live preview while a take is recorded.

The reduced path of the preview (``capture/preview.py``): small images (a quarter of a
studio camera's width), one colour-difference threshold per pixel (``foreground_score``,
shadows discounted anywhere), a visual hull on a 2 cm grid read from per-camera pixel look-up
tables that are computed once per rig (coarse-to-fine: 8, 4, 2 cm, each level testing only
the children of the cells the level above kept), marching cubes on the lightly smoothed
occupancy, then the same skeleton core as the recorded take (``initial_skeleton``). No
Poisson, no refinement, no cross-view filling: the recorded take is processed by the full
pipeline later; this only has to be quick and roughly right.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Annotated

import cv2
import numpy as np
import pydantic.dataclasses
from pydantic import Field, NonNegativeInt, PositiveFloat, PositiveInt
from scipy import ndimage
from skimage.measure import marching_cubes

from stc_service.reconstruction.calib import CameraCalib
from stc_service.reconstruction.errors import FailureReason, ReconstructionError
from stc_service.reconstruction.hull import VolumeBox, check_view_counts
from stc_service.reconstruction.silhouette import SilhouetteParams
from stc_service.skeleton.initial import FrameSkeleton, InitialParams, initial_skeleton

BEHIND_PX = -1.0e6
"""The pixel coordinate a cell behind a camera gets: outside every image, and finite, so
that the finer levels' offsets and the rounding need no NaN handling."""
VIEW_BATCH = 10
"""Views a hull level tests its cells against at once, before dropping the cells already
carved (small enough that the empty space dies after the first batches, large enough that
the per-batch overhead stays small)."""
VIEW_STRIDE = 5
"""The hull takes the views in this stride (0, 5, 10, ..., 1, 6, ...): neighbouring cameras
see the volume alike, spread ones carve it from around the rig."""


@pydantic.dataclasses.dataclass(frozen=True)
class PreviewParams:
    """Settings of the quick path.

    width : preview image width in pixels (the height follows the camera's aspect)
    voxel_size : finest hull voxel, metres
    levels : hull resolutions; the coarsest voxel is voxel_size * 2**(levels - 1)
    threshold : foreground score (grey levels, ``foreground_score``) that marks a pixel
    max_missed_views : silhouettes a voxel may fall outside of and still be kept
    min_views : cameras that must see a voxel for it to count
    smooth_sigma : Gaussian smoothing of the occupancy before marching cubes, voxels
    grow_px : every silhouette grown by this many pixels on the finest level (an arm is
        about 3 px wide at 1/8 scale: a cell centre a pixel off falls outside it)
    iso_level : the marching cubes level on the smoothed occupancy (0.5: the cells'
        boundary; higher: a thinner body, undoing part of ``grow_px``)
    """

    width: Annotated[int, Field(ge=16)] = 512
    voxel_size: PositiveFloat = 0.02
    levels: PositiveInt = 3
    threshold: float = 14.0
    max_missed_views: NonNegativeInt = 1
    min_views: int = 4
    smooth_sigma: float = 0.8
    grow_px: int = 1
    iso_level: float = 0.5

    def __post_init__(self) -> None:
        check_view_counts("PreviewParams", self.max_missed_views, self.min_views)


def preview_size(camera: CameraCalib, width: int) -> tuple[int, int]:
    """(width, height) of ``camera``'s preview images at ``width`` pixels across."""
    width = min(width, camera.width)
    return width, max(1, round(camera.height * width / camera.width))


def shrink(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """image (H, W[, 3]) uint8 -> (size[1], size[0][, 3]) uint8, area-averaged."""
    if image.shape[1] == size[0] and image.shape[0] == size[1]:
        return image
    return cv2.resize(image, size, interpolation=cv2.INTER_AREA)


class PreviewRig:
    """The look-up tables of one rig: built once (under a second), used for every frame set.

    Only the coarsest grid is projected through the full camera model; a child cell's
    pixel is its parent's plus a per-camera, per-octant offset (the projection's change
    over half a cell at the volume's centre). At 1/8 scale a 1 cm step is about 0.4 px, so
    the offset's error across the volume (its depth varies by a third) stays well under a
    pixel.
    """

    def __init__(
        self,
        cameras: Sequence[CameraCalib],
        volume: VolumeBox,
        params: PreviewParams | None = None,
    ) -> None:
        self.params = params or PreviewParams()
        self.cameras = tuple(_shrunk(c, preview_size(c, self.params.width)) for c in cameras)
        self.volume = volume
        lo = np.asarray(volume.lo, dtype=np.float64)
        hi = np.asarray(volume.hi, dtype=np.float64)
        self.lo = lo
        self.coarse_size = self.params.voxel_size * 2 ** (self.params.levels - 1)
        self.coarse_shape = tuple(
            int(n) for n in np.maximum(1, np.ceil((hi - lo) / self.coarse_size))
        )
        axes = [
            lo[a] + (np.arange(self.coarse_shape[a]) + 0.5) * self.coarse_size for a in range(3)
        ]
        centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        coarse_uv = np.empty((len(self.cameras), len(centres), 2), dtype=np.float32)
        for k, cam in enumerate(self.cameras):
            projection = cam.project(centres)
            coarse_uv[k] = np.where(projection.valid[:, None], projection.uv + 0.5, BEHIND_PX)
        self.coarse_u = np.ascontiguousarray(coarse_uv[..., 0])
        """(n_cameras, n_coarse_cells) float32 pixel column of each coarse cell's centre plus
        half a pixel (pixel centres are at integers: its pixel is the floor), ``BEHIND_PX``
        behind the camera; ``coarse_v`` its row"""
        self.coarse_v = np.ascontiguousarray(coarse_uv[..., 1])
        middle = 0.5 * (lo + hi)
        octants = np.array([(a, b, c) for a in (0, 1) for b in (0, 1) for c in (0, 1)]) - 0.5
        self.offsets: list[np.ndarray] = []
        """per finer level: (n_cameras, 8, 2) float32 pixel offset of each child octant"""
        for level in range(1, self.params.levels):
            step = self.coarse_size / 2**level  # child centre = parent centre +- step / 2
            at = middle + octants * step
            per_cam = np.stack(
                [cam.project(at).uv - cam.project(middle[None]).uv for cam in self.cameras]
            )
            self.offsets.append(per_cam.astype(np.float32))
        nearest = np.array(
            [float(np.min(np.linalg.norm(centres - cam.center, axis=1))) for cam in self.cameras]
        )
        focal = np.array([cam.focal for cam in self.cameras])
        self.radius_px = [
            np.ceil(focal * self.coarse_size / 2**level * 0.87 / np.maximum(nearest, 0.1)).astype(
                int
            )
            for level in range(self.params.levels)
        ]
        """per level: (n_cameras,) how far each view's mask is grown to test a whole cell
        (half the cell's diagonal seen from the camera's nearest cell)"""

    def silhouettes(
        self, images: Mapping[str, np.ndarray], plates: Mapping[str, PreviewPlate]
    ) -> dict[str, np.ndarray]:
        """camera id -> (h, w) bool foreground of the views in ``images`` (preview size).

        images : camera id -> (H, W[, 3]) uint8 at any size (shrunk to the preview's)
        plates : :meth:`plates` of the take's clean plates
        """
        masks = {}
        for cam in self.cameras:
            if cam.id not in images or cam.id not in plates:
                continue
            # no opening: an arm is 3 px wide at 1/8 scale; the specks of sensor noise are
            # carved away by the other views
            masks[cam.id] = foreground_mask_near_person(
                shrink(images[cam.id], (cam.width, cam.height)),
                plates[cam.id],
                self.params.threshold,
            )
        return masks

    def plates(self, backgrounds: Mapping[str, np.ndarray]) -> dict[str, PreviewPlate]:
        """The take's clean plates, shrunk to the preview size with their share of the
        foreground decision computed (once per take: the plates do not change).

        backgrounds : camera id -> (H, W[, 3]) uint8 at any size
        """
        return {
            cam.id: PreviewPlate.of(shrink(backgrounds[cam.id], (cam.width, cam.height)))
            for cam in self.cameras
            if cam.id in backgrounds
        }

    def occupancy(
        self, masks: Mapping[str, np.ndarray], view_batch: int = VIEW_BATCH
    ) -> np.ndarray:
        """The hull of the silhouettes on the finest grid.

        Each level tests its cells against the views a few at a time and drops a cell as
        soon as it has fallen outside more than ``max_missed_views`` silhouettes: the same
        cells as testing every view, for a fraction of the look-ups (most of the coarse
        grid is empty space that the first views already carve).

        masks : camera id -> (h, w) bool at preview size (an absent camera is a missing view)
        view_batch : views tested at once (the hull is the same for any)
        returns : inside (nx, ny, nz) bool on the finest grid, from ``self.lo``
        """
        used = [k for k, cam in enumerate(self.cameras) if cam.id in masks]
        if len(used) < self.params.min_views:
            raise ReconstructionError(
                FailureReason.TOO_FEW_VIEWS,
                f"{len(used)} views for the preview, it needs {self.params.min_views}",
            )
        # spread views first: each batch sees the volume from around the rig
        used = [used[i] for i in np.argsort(np.arange(len(used)) % VIEW_STRIDE, kind="stable")]
        height, width = self.cameras[used[0]].shape
        cameras = np.array(used)
        shape = self.coarse_shape
        cells = np.arange(int(np.prod(shape)))
        boxes = [_box(masks[self.cameras[k].id]) for k in used]
        pixels = _CellPixels(self.coarse_u, self.coarse_v, cameras)
        for level in range(self.params.levels):
            if level:
                cells, shape = _children(cells, shape)
                pixels = pixels.children(self.offsets[level - 1][cameras])
            grow = level < self.params.levels - 1
            missed = np.zeros(len(cells), dtype=np.int32)
            seen_by = np.zeros(len(cells), dtype=np.int32)
            alive = np.arange(len(cells))
            for first in range(0, len(used), view_batch):
                rows = slice(first, min(first + view_batch, len(used)))
                n_rows = rows.stop - first
                stack = np.zeros((n_rows, height * width + 1), dtype=np.uint8)  # 0 or 1
                for row, at in enumerate(range(first, rows.stop)):
                    k = used[at]
                    r = int(self.radius_px[level][k]) + 1 if grow else self.params.grow_px
                    _grow_into(
                        stack[row, :-1].reshape(height, width),
                        masks[self.cameras[k].id],
                        boxes[at],
                        r,
                    )
                stack[:, -1] = 1  # a view that does not see the cell carves nothing
                cu, cv = pixels.look_up(rows, alive)
                # the tables hold pixel + 0.5: the pixel is the cast's floor wherever the
                # cell is seen (decided on the floats: a projection far outside the image
                # would not fit the cast)
                seen = (cu >= 0) & (cv >= 0) & (cu < width) & (cv < height)
                pixel = cv.astype(np.int32)
                pixel *= width
                pixel += cu.astype(np.int32)
                pixel[~seen] = height * width
                pixel += (np.arange(n_rows, dtype=np.int32) * (height * width + 1))[:, None]
                inside = stack.ravel()[pixel].sum(axis=0, dtype=np.int32)
                missed[alive] += n_rows - inside
                seen_by[alive] += seen.sum(axis=0, dtype=np.int32)
                alive = alive[missed[alive] <= self.params.max_missed_views]
            alive = alive[seen_by[alive] >= self.params.min_views]
            if len(alive) == 0:
                raise ReconstructionError(
                    FailureReason.NO_PERSON, "the preview hull is empty: nobody in the views"
                )
            if level < self.params.levels - 1:
                pixels = pixels.survivors(alive)
            cells = cells[alive]
        occupied = np.zeros(int(np.prod(shape)), dtype=bool)
        occupied[cells] = True
        return occupied.reshape(shape)

    def mesh(self, inside: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """inside (nx, ny, nz) bool on the finest grid -> (vertices (V, 3) world metres,
        faces (F, 3) int64 outward)."""
        size = self.params.voxel_size
        nonzero = np.argwhere(inside)
        start = np.maximum(nonzero.min(axis=0) - 2, 0)
        stop = nonzero.max(axis=0) + 3
        crop = inside[start[0] : stop[0], start[1] : stop[1], start[2] : stop[2]]
        padded = np.pad(crop.astype(np.float32), 2)
        field = ndimage.gaussian_filter(padded, self.params.smooth_sigma)
        vertices, faces, _, _ = marching_cubes(
            field, self.params.iso_level, spacing=(size, size, size)
        )
        origin = self.lo + (start - 2 + 0.5) * size
        vertices = vertices.astype(np.float64) + origin
        faces = faces.astype(np.int64)
        # marching cubes orients the faces towards the lower values (outward here); check
        a, b, c = (vertices[faces[:, i]] for i in range(3))
        if np.einsum("ij,ij->i", a, np.cross(b, c)).sum() < 0:
            faces = faces[:, ::-1].copy()
        return vertices, faces


@dataclass(frozen=True)
class PlateTerms:
    """A clean plate's share of :func:`foreground_mask`'s arithmetic (once per take).

    planes : (H, W, C) float32, the plate (C = 3, or 1 for a grey camera)
    norm2 : (H, W) float32, its squared length (a grey pixel counts as three equal channels)
    inverse_norm2 : (H, W) float32, ``1 / max(norm2, 1)``
    """

    planes: np.ndarray
    norm2: np.ndarray
    inverse_norm2: np.ndarray

    @classmethod
    def of(cls, plate: np.ndarray) -> PlateTerms:
        """plate : (H, W, 3) or (H, W) uint8."""
        planes = np.ascontiguousarray(plate.reshape(*plate.shape[:2], -1), dtype=np.float32)
        norm2 = _channel_sum(planes * planes)
        return cls(planes, norm2, 1.0 / np.maximum(norm2, 1.0))

    @property
    def shape(self) -> tuple[int, ...]:
        """The plate image's shape: (H, W, 3) or (H, W)."""
        return self.planes.shape if self.planes.shape[2] > 1 else self.planes.shape[:2]

    def crop(self, rows: slice, columns: slice) -> PlateTerms:
        """The terms of a window of the plate (views, no copy)."""
        return PlateTerms(
            self.planes[rows, columns], self.norm2[rows, columns], self.inverse_norm2[rows, columns]
        )


@dataclass(frozen=True)
class PreviewPlate:
    """One camera's clean plate at the preview size, ready for
    :func:`foreground_mask_near_person`: its terms at every pixel, and on every ``step``-th
    pixel of every ``step``-th row (``coarse``)."""

    whole: PlateTerms
    coarse: PlateTerms
    step: int

    @classmethod
    def of(cls, plate: np.ndarray) -> PreviewPlate:
        """plate : (H, W, 3) or (H, W) uint8 at the preview size."""
        step = person_box_step(plate.shape[1])
        return cls(PlateTerms.of(plate), PlateTerms.of(plate[::step, ::step]), step)


def foreground_mask(
    image: np.ndarray, background: np.ndarray | PlateTerms, threshold: float
) -> np.ndarray:
    """``silhouette.foreground_score(image, background) > threshold`` without the blur, in
    one pass of float32 channel planes: the preview's decision at several times less cost.

    The squared distances are compared (no square roots). With ``a = img.bg / |bg|^2`` the
    chroma distortion ``|img - a bg|^2`` is ``|img|^2 - a img.bg`` (``img.bg`` is 0 where
    ``|bg|`` is).

    image : (H, W, 3) or (H, W) uint8
    background : the clean plate, (H, W, 3) or (H, W) uint8, or its :class:`PlateTerms`
    returns : (H, W) bool
    """
    plate = background if isinstance(background, PlateTerms) else PlateTerms.of(background)
    if image.shape != plate.shape:
        raise ValueError(f"image {image.shape} and clean plate {plate.shape} differ in size")
    img = image.reshape(*image.shape[:2], -1).astype(np.float32)
    dot = _channel_sum(img * plate.planes)
    img_norm2 = _channel_sum(img * img)
    ratio = dot * plate.inverse_norm2
    distance2 = img_norm2 - 2 * dot
    distance2 += plate.norm2
    shadow_like = (ratio >= SilhouetteParams().shadow_min_ratio) & (ratio < 1.0)
    np.copyto(distance2, img_norm2 - ratio * dot, where=shadow_like)  # the chroma distortion
    return distance2 > threshold * threshold


def _channel_sum(planes: np.ndarray) -> np.ndarray:
    """(H, W, C) float32 -> (H, W) float32 sum over the channels, a grey one counted thrice."""
    if planes.shape[2] == 1:
        return 3 * planes[:, :, 0]
    return cv2.transform(planes, np.ones((1, planes.shape[2]), np.float32))


COARSE_BOX_WIDTH_PX = 128
"""The width of the coarse mask that finds each view's person box: the steps between its
pixels are ``person_box_step`` (2 at 256 px, 4 at 512 px)."""
PERSON_BOX_MARGIN_STEPS = 4
"""How far beyond the coarse mask's box the full mask is computed, in coarse steps: a limb
thinner than a step can vanish from the coarse mask, and its end with it."""


def person_box_step(width: int) -> int:
    """Pixels between the coarse mask's samples for an image ``width`` px wide: a limb at
    least this thick is always sampled."""
    return max(2, width // COARSE_BOX_WIDTH_PX)


def foreground_mask_near_person(
    image: np.ndarray, background: np.ndarray | PreviewPlate, threshold: float
) -> np.ndarray:
    """:func:`foreground_mask`, computed only inside the box of the foreground seen on a
    coarse grid (every ``person_box_step`` pixels; grown by ``PERSON_BOX_MARGIN_STEPS``
    steps); False outside it.

    The person fills a fraction of a studio camera's frame: at 512 px this costs a third to
    a half of the whole image's mask, the same pixels wherever the person is (a limb as
    thick as a step is always found).
    image : (H, W, 3) or (H, W) uint8
    background : the clean plate, the same size, or its :class:`PreviewPlate`
    returns : (H, W) bool
    """
    plate = background if isinstance(background, PreviewPlate) else PreviewPlate.of(background)
    if image.shape != plate.whole.shape:
        raise ValueError(f"image {image.shape} and clean plate {plate.whole.shape} differ in size")
    step = plate.step
    coarse = foreground_mask(np.ascontiguousarray(image[::step, ::step]), plate.coarse, threshold)
    rows, columns = np.flatnonzero(coarse.any(axis=1)), np.flatnonzero(coarse.any(axis=0))
    mask = np.zeros(image.shape[:2], dtype=bool)
    if len(rows) == 0:
        return mask
    m = PERSON_BOX_MARGIN_STEPS * step
    box = (
        slice(max(0, step * rows[0] - m), step * (rows[-1] + 1) + m),
        slice(max(0, step * columns[0] - m), step * (columns[-1] + 1) + m),
    )
    mask[box] = foreground_mask(image[box], plate.whole.crop(*box), threshold)
    return mask


def _box(mask: np.ndarray) -> tuple[slice, slice] | None:
    """The rows and columns of ``mask``'s (h, w) bool True pixels, None if it has none."""
    x, y, w, h = cv2.boundingRect(np.ascontiguousarray(mask).view(np.uint8))
    return (slice(y, y + h), slice(x, x + w)) if w and h else None


def _grow_into(
    out: np.ndarray, mask: np.ndarray, box: tuple[slice, slice] | None, radius: int
) -> None:
    """``out`` (h, w) uint8, zeros -> 1 where ``mask`` (h, w) bool dilated by a square of
    ``radius`` pixels is; only the mask's ``box`` (:func:`_box`) grown by the radius is
    touched, the mask being empty outside it."""
    if box is None:
        return
    height, width = mask.shape
    rows = slice(max(0, box[0].start - radius), min(height, box[0].stop + radius))
    columns = slice(max(0, box[1].start - radius), min(width, box[1].stop + radius))
    window = np.ascontiguousarray(mask[rows, columns]).view(np.uint8)
    kernel = np.ones((2 * radius + 1, 2 * radius + 1), np.uint8)
    out[rows, columns] = cv2.dilate(window, kernel) if radius else window


def _shrunk(camera: CameraCalib, size: tuple[int, int]) -> CameraCalib:
    """``camera`` at the preview ``size`` (width, height), matching ``cv2.resize``: pixel
    centres at integers, so the principal point moves by half a pixel of each scale."""
    if (camera.width, camera.height) == size:
        return camera
    sx, sy = size[0] / camera.width, size[1] / camera.height
    K = camera.K.copy()
    K[0, 0] *= sx
    K[1, 1] *= sy
    K[0, 1] *= sx
    K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
    K[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
    return CameraCalib(camera.id, K, camera.dist, camera.R, camera.t, size[0], size[1])


class _CellPixels:
    """The pixels of one hull level's cells in the views used, looked up only for the cells
    still alive: a child's are its parent's plus its octant's offset, so the children of
    the level above's survivors are never all laid out in every view.

    u, v : (table rows, parents) float32 pixel column and row (plus half a pixel) of the
        parents (or of the cells themselves, without offsets)
    view_rows : (views,) the table's row of each view used
    offsets : (views, 8, 2) float32 child octant offsets, or None (the cells are the table's)
    """

    def __init__(
        self,
        u: np.ndarray,
        v: np.ndarray,
        view_rows: np.ndarray,
        offsets: np.ndarray | None = None,
    ) -> None:
        self.u, self.v, self.view_rows, self.offsets = u, v, view_rows, offsets

    def look_up(self, views: slice, cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(views, len(cells)) u and v of ``cells`` (indices on this level) in ``views``."""
        rows = self.view_rows[views]
        if self.offsets is None:
            at = np.ix_(rows, cells)
            return self.u[at], self.v[at]
        # children are octant-major (``_children``): child i is octant i // n of parent i % n
        parent, octant = np.divmod(cells, self.u.shape[1])[::-1]
        offsets = self.offsets[views]
        return (
            self.u[rows][:, parent] + offsets[:, octant, 0],
            self.v[rows][:, parent] + offsets[:, octant, 1],
        )

    def survivors(self, cells: np.ndarray) -> _CellPixels:
        """The table of ``cells`` in every view, without offsets (the next level's parents)."""
        u, v = self.look_up(slice(None), cells)
        return _CellPixels(u, v, np.arange(len(self.view_rows)))

    def children(self, offsets: np.ndarray) -> _CellPixels:
        """These cells as parents of the next level, its octant ``offsets`` (views, 8, 2)."""
        return _CellPixels(self.u, self.v, self.view_rows, offsets)


def _children(cells: np.ndarray, shape: tuple[int, ...]) -> tuple[np.ndarray, tuple[int, int, int]]:
    """The 8 children of each flat cell index, octant by octant (``(8, cells)`` raveled:
    the order of ``PreviewRig.occupancy``'s pixel tables), as flat indices on the grid of
    twice ``shape``; and that grid's shape."""
    i, j, k = np.unravel_index(cells, shape)
    octants = np.array([(a, b, c) for a in (0, 1) for b in (0, 1) for c in (0, 1)])
    fine = (2 * shape[0], 2 * shape[1], 2 * shape[2])
    ci = (2 * i[None, :] + octants[:, 0, None]).ravel()
    cj = (2 * j[None, :] + octants[:, 1, None]).ravel()
    ck = (2 * k[None, :] + octants[:, 2, None]).ravel()
    return np.ravel_multi_index((ci, cj, ck), fine), fine


def preview_skeleton(
    rig: PreviewRig,
    images: Mapping[str, np.ndarray],
    plates: Mapping[str, PreviewPlate],
    facing: np.ndarray,
    skeleton: InitialParams | None = None,
) -> FrameSkeleton:
    """The quick skeleton of one frame set.

    images : camera id -> (H, W[, 3]) uint8 at any size (shrunk to the preview's)
    plates : ``rig.plates`` of the take's clean plates
    facing : (3,) the actor's expected forward direction
    raises : ReconstructionError (too few views, nobody), MeshRejected (not a person)
    """
    masks = rig.silhouettes(images, plates)
    inside = rig.occupancy(masks)
    vertices, faces = rig.mesh(inside)
    return initial_skeleton(vertices, faces, skeleton, facing=facing)
