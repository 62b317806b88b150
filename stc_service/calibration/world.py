"""The world frame from the board lying on the floor, and similarity alignment of point sets.

World (docs/architecture.md): metres, right-handed, +z up, floor z = 0. The board lies printed face
up: its centre at world (x, y), its x axis (the square columns) at ``yaw_deg`` from world
+x, its printed face ``thickness_m`` above the floor. The board frame's y axis runs down
the printed page and its z axis into the board, so for yaw 0 they point along world -y
and -z. With the default placement the world origin is the board's centre.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from stc_service.calibration.board import BoardSpec
from stc_service.calibration.camera_model import CameraModel
from stc_service.calibration.errors import CalibrationError


@dataclass(frozen=True)
class FloorPlacement:
    """Where the floor board lies in the world frame being defined."""

    center_xy: tuple[float, float] = (0.0, 0.0)
    yaw_deg: float = 0.0
    thickness_m: float = 0.0


def world_from_floor_board(
    spec: BoardSpec, placement: FloorPlacement | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The board -> world transform of the floor board: R (3, 3), t (3,)."""
    placement = placement or FloorPlacement()
    yaw = np.radians(placement.yaw_deg)
    x_axis = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    z_axis = np.array([0.0, 0.0, -1.0])
    y_axis = np.cross(z_axis, x_axis)
    R = np.column_stack([x_axis, y_axis, z_axis])
    width, height = spec.size_m
    centre = np.array([*placement.center_xy, placement.thickness_m])
    return R, centre - R @ np.array([width / 2.0, height / 2.0, 0.0])


def cameras_below_floor(cameras: Sequence[CameraModel]) -> list[str]:
    """Ids of cameras whose centre lies below z = 0 (a floor frame that is not the floor)."""
    return [c.id for c in cameras if c.center[2] < 0.0]


def check_floor_frame(cameras: Sequence[CameraModel], floor_frame: int) -> None:
    """Raise if most cameras sit under the 'floor': that frame was not the board face up
    on the floor."""
    below = cameras_below_floor(cameras)
    if len(below) > len(cameras) / 2:
        raise CalibrationError(
            f"{len(below)} of {len(cameras)} cameras come out below the floor board of frame "
            f"{floor_frame}: that frame does not show the board lying face up on the floor; "
            "pass the right floor frame"
        )


def similarity_transform(
    source: np.ndarray, target: np.ndarray, with_scale: bool = True
) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares s, R, t with target ~ s R source + t (Umeyama).

    source, target : (N, 3) float, N >= 3 not collinear
    """
    src = np.asarray(source, dtype=np.float64)
    dst = np.asarray(target, dtype=np.float64)
    if src.shape != dst.shape or src.ndim != 2 or len(src) < 3:
        raise CalibrationError("similarity alignment needs two (N, 3) point sets, N >= 3")
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - mu_s, dst - mu_d
    U, S, Vt = np.linalg.svd(b.T @ a / len(src))
    D = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        D[2, 2] = -1.0
    R = U @ D @ Vt
    var = float(np.mean(np.sum(a**2, axis=1)))
    s = float(np.trace(np.diag(S) @ D) / var) if with_scale and var > 0 else 1.0
    return s, R, mu_d - s * R @ mu_s


def transform_camera(camera: CameraModel, s: float, R: np.ndarray, t: np.ndarray) -> CameraModel:
    """The camera after the world moves by X' = s R X + t (intrinsics unchanged)."""
    # x_cam = R_c X + t_c = R_c R^T (X' - t) / s + t_c  ->  scale the camera frame by s
    R_new = camera.R @ R.T
    t_new = s * camera.t - R_new @ t
    return camera.with_pose(R_new, t_new)
