"""One sparse bundle adjustment over all cameras and board poses (scipy ``least_squares``).

Unknowns: per camera its pose (rotation vector, centre) and intrinsics (fx, fy, cx, cy, k1, k2,
p1, p2, k3; any of them can be held fixed), per board frame its pose in the world. Frames
listed as fixed (the floor board, which defines the world) hold the gauge. Residuals are
the reprojection errors of every detected corner, in pixels, under a robust loss so that
a few bad detections cannot pull the rig. Each residual depends on one camera and one
frame only; ``jac_sparsity`` tells scipy so, which makes the finite-difference Jacobian
cost a few dozen residual evaluations whatever the rig's size.

Poses are parameterised about points the data pins down — a camera by its centre, a
board by the centroid of its observed corners — rather than by translations, which
couple strongly with the rotations and slow the solver down in long, flat valleys.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix, csr_matrix

from stc_service.calibration.camera_model import (
    CameraModel,
    intrinsics_from_vector,
    intrinsics_vector,
    project_camera_points,
    rotation_vector,
    rotations,
)
from stc_service.calibration.errors import CalibrationError

CAMERA_PARAMS = 15
"""rvec (3), centre (3), fx, fy, cx, cy, k1, k2, p1, p2, k3."""
FRAME_PARAMS = 6
_K3 = 14
_TANGENTIAL = (12, 13)
_MIN_DEPTH = 1e-6


@dataclass(frozen=True)
class BundleOptions:
    """loss : scipy's robust loss; loss_scale_px : where it turns robust (pixels)
    fix_intrinsics : refine poses only; fix_k3 / fix_tangential : hold those at their value
    """

    loss: Literal["linear", "huber", "soft_l1", "cauchy"] = "soft_l1"
    loss_scale_px: float = 1.0
    fix_intrinsics: bool = False
    fix_k3: bool = True
    fix_tangential: bool = False
    max_nfev: int = 100
    cost_tolerance: float = 1e-6
    """Stop when an iteration lowers the cost by less than this fraction (1e-6 of ~1000
    squared pixels is far below what moves a camera)."""


@dataclass(frozen=True, eq=False)
class Observations:
    """Detected board corners.

    camera : (M,) int, index into the cameras; frame : (M,) int, index into the frames
    board_points : (M, 3) float, the corners in the board frame, metres
    pixels : (M, 2) float, where they were detected
    """

    camera: np.ndarray
    frame: np.ndarray
    board_points: np.ndarray
    pixels: np.ndarray

    def __len__(self) -> int:
        return len(self.camera)


@dataclass(frozen=True, eq=False)
class BundleResult:
    """Refined cameras and frames (board -> world rotations (F, 3, 3), translations (F, 3));
    residuals (M, 2)
    pixels at the solution; the optimiser's cost, evaluations and message."""

    cameras: tuple[CameraModel, ...]
    frame_rotations: np.ndarray
    frame_translations: np.ndarray
    residuals: np.ndarray
    cost: float
    evaluations: int
    message: str

    def rms_px(self, mask: np.ndarray | None = None) -> float:
        r = self.residuals if mask is None else self.residuals[mask]
        return float(np.sqrt(np.mean(np.sum(r**2, axis=1)))) if len(r) else float("nan")


class _Layout:
    """Which entries of the camera and frame parameter tables the optimiser moves."""

    def __init__(
        self,
        n_cameras: int,
        n_frames: int,
        fixed_frames: Sequence[int],
        options: BundleOptions,
    ) -> None:
        camera_free = np.ones(CAMERA_PARAMS, dtype=bool)
        if options.fix_intrinsics:
            camera_free[6:] = False
        if options.fix_k3:
            camera_free[_K3] = False
        if options.fix_tangential:
            camera_free[list(_TANGENTIAL)] = False
        self.camera_free = np.tile(camera_free, (n_cameras, 1))
        self.frame_free = np.ones((n_frames, FRAME_PARAMS), dtype=bool)
        self.frame_free[list(fixed_frames)] = False
        self.n_camera_free = int(self.camera_free.sum())

    def pack(self, camera_table: np.ndarray, frame_table: np.ndarray) -> np.ndarray:
        return np.concatenate([camera_table[self.camera_free], frame_table[self.frame_free]])

    def unpack(
        self, x: np.ndarray, camera_table: np.ndarray, frame_table: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        cams = camera_table.copy()
        frames = frame_table.copy()
        cams[self.camera_free] = x[: self.n_camera_free]
        frames[self.frame_free] = x[self.n_camera_free :]
        return cams, frames

    def sparsity(self, obs: Observations) -> csr_matrix:
        """(2M, n_free) 0/1: residual rows of an observation x its camera's and frame's columns."""
        camera_columns = np.full(self.camera_free.shape, -1, dtype=np.int64)
        camera_columns[self.camera_free] = np.arange(self.n_camera_free)
        frame_columns = np.full(self.frame_free.shape, -1, dtype=np.int64)
        frame_columns[self.frame_free] = self.n_camera_free + np.arange(int(self.frame_free.sum()))
        columns = np.concatenate([camera_columns[obs.camera], frame_columns[obs.frame]], axis=1)
        rows = np.repeat(np.arange(len(obs)), columns.shape[1]).reshape(columns.shape)
        keep = columns >= 0
        r = np.concatenate([2 * rows[keep], 2 * rows[keep] + 1])
        c = np.concatenate([columns[keep], columns[keep]])
        n_cols = self.n_camera_free + int(self.frame_free.sum())
        return coo_matrix((np.ones(len(r)), (r, c)), shape=(2 * len(obs), n_cols)).tocsr()


def _camera_table(cameras: Sequence[CameraModel]) -> np.ndarray:
    """(C, 15): rotation vector, centre, intrinsics."""
    return np.array(
        [
            np.concatenate([rotation_vector(c.R), c.center, intrinsics_vector(c.K, c.dist)])
            for c in cameras
        ]
    )


def frame_pivots(obs: Observations, n_frames: int) -> np.ndarray:
    """Centroid of each frame's observed board points, board frame: (F, 3) float64."""
    sums = np.zeros((n_frames, 3))
    np.add.at(sums, obs.frame, obs.board_points)
    counts = np.bincount(obs.frame, minlength=n_frames)[:, None]
    return sums / np.maximum(counts, 1)


def _frame_table(frame_R: np.ndarray, frame_t: np.ndarray, pivots: np.ndarray) -> np.ndarray:
    """(F, 6): rotation vector, world position of the pivot."""
    return np.array(
        [
            np.concatenate([rotation_vector(R), R @ p + t])
            for R, t, p in zip(frame_R, frame_t, pivots, strict=True)
        ]
    ).reshape(-1, FRAME_PARAMS)


def reprojection_residuals(
    camera_table: np.ndarray, frame_table: np.ndarray, pivots: np.ndarray, obs: Observations
) -> np.ndarray:
    """Projected minus detected pixels of every observation: (M, 2) float64."""
    R_cam = rotations(camera_table[:, :3])
    R_frame = rotations(frame_table[:, :3])
    local = obs.board_points - pivots[obs.frame]
    world = np.einsum("mij,mj->mi", R_frame[obs.frame], local) + frame_table[obs.frame, 3:6]
    world -= camera_table[obs.camera, 3:6]
    cam = np.einsum("mij,mj->mi", R_cam[obs.camera], world)
    cam[:, 2] = np.maximum(cam[:, 2], _MIN_DEPTH)
    return project_camera_points(cam, camera_table[obs.camera, 6:]) - obs.pixels


def bundle_adjust(
    cameras: Sequence[CameraModel],
    frame_R: np.ndarray,
    frame_t: np.ndarray,
    obs: Observations,
    fixed_frames: Sequence[int],
    options: BundleOptions | None = None,
) -> BundleResult:
    """Refine cameras and board poses together.

    frame_R : (F, 3, 3), frame_t : (F, 3), board -> world, first guesses
    fixed_frames : frame indices held at their pose (at least one: the gauge)
    """
    options = options or BundleOptions()
    if not fixed_frames:
        raise CalibrationError("bundle adjustment needs a fixed frame (the floor board)")
    if len(obs) == 0:
        raise CalibrationError("bundle adjustment has no observations")
    camera_table = _camera_table(cameras)
    pivots = frame_pivots(obs, len(frame_R))
    frame_table = _frame_table(frame_R, frame_t, pivots)
    layout = _Layout(len(cameras), len(frame_table), fixed_frames, options)

    def residuals(x: np.ndarray) -> np.ndarray:
        cams, frames = layout.unpack(x, camera_table, frame_table)
        return reprojection_residuals(cams, frames, pivots, obs).ravel()

    solution = least_squares(
        residuals,
        layout.pack(camera_table, frame_table),
        jac_sparsity=layout.sparsity(obs),
        loss=options.loss,
        f_scale=options.loss_scale_px,
        x_scale="jac",
        method="trf",
        tr_solver="lsmr",
        max_nfev=options.max_nfev,
        ftol=options.cost_tolerance,
        xtol=1e-10,
        gtol=1e-10,
    )
    cams, frames = layout.unpack(solution.x, camera_table, frame_table)
    refined = []
    for camera, row in zip(cameras, cams, strict=True):
        K, dist = intrinsics_from_vector(row[6:])
        R = rotations(row[:3])[0]
        refined.append(
            CameraModel(camera.id, camera.width, camera.height, K, dist, R, -R @ row[3:6])
        )
    R_frames = rotations(frames[:, :3])
    return BundleResult(
        cameras=tuple(refined),
        frame_rotations=R_frames,
        frame_translations=frames[:, 3:6] - np.einsum("fij,fj->fi", R_frames, pivots),
        residuals=reprojection_residuals(cams, frames, pivots, obs),
        cost=float(solution.cost),
        evaluations=int(solution.nfev),
        message=str(solution.message),
    )
