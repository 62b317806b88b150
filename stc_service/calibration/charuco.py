"""The ChArUco route, on detections: intrinsics per camera -> pose graph -> bundle adjustment.

Input is every camera's board sightings over a calibration take whose floor frame shows
the board lying on the floor (it fixes the world frame). Cameras that cannot be calibrated
(no sightings, too few, no link to the floor board) are reported with the reason and left
out; they are never placed by guesswork.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from stc_service.calibration.board import BoardSpec
from stc_service.calibration.bundle import BundleOptions, BundleResult, Observations, bundle_adjust
from stc_service.calibration.camera_model import CameraModel
from stc_service.calibration.detect import Sighting
from stc_service.calibration.errors import CalibrationError
from stc_service.calibration.extrinsics import BoardPose, board_pose, build_pose_graph
from stc_service.calibration.intrinsics import (
    CameraCalibrationError,
    IntrinsicsOptions,
    IntrinsicsResult,
    calibrate_intrinsics,
)
from stc_service.calibration.report import CalibrationReport, CameraReport
from stc_service.calibration.world import FloorPlacement, check_floor_frame, world_from_floor_board


@dataclass(frozen=True)
class CameraSlot:
    """A camera to calibrate: its id and image size (nothing of its old calibration)."""

    id: str
    width: int
    height: int


@dataclass(frozen=True)
class CharucoOptions:
    """gross_outlier_px : a sighting this far off the pose-graph guess is dropped before the
    bundle adjustment; outlier_rms_px : after the first adjustment, sightings above this
    and 4x the median RMS are dropped and the adjustment is run again."""

    intrinsics: IntrinsicsOptions = field(default_factory=IntrinsicsOptions)
    bundle: BundleOptions = field(default_factory=BundleOptions)
    floor: FloorPlacement = field(default_factory=FloorPlacement)
    gross_outlier_px: float = 20.0
    outlier_rms_px: float = 1.0
    max_board_rms_px: float = 3.0
    """Median intrinsics RMS above this means the board spec does not fit the detections."""


@dataclass(frozen=True, eq=False)
class CharucoCalibration:
    """cameras : the calibrated ones (world frame of the floor board); frames : frame index
    -> board -> world (R, t) of every board pose in the adjustment."""

    cameras: tuple[CameraModel, ...]
    report: CalibrationReport
    frames: dict[int, tuple[np.ndarray, np.ndarray]]
    bundle: BundleResult


def calibrate_charuco(
    slots: Sequence[CameraSlot],
    sightings: Sequence[Sighting],
    spec: BoardSpec,
    floor_frame: int,
    options: CharucoOptions | None = None,
) -> CharucoCalibration:
    """Calibrate every camera that the board reached. Raises :class:`CalibrationError` when
    nothing usable is left (no board, no floor frame, a board spec that does not fit)."""
    options = options or CharucoOptions()
    by_camera: dict[str, list[Sighting]] = {s.id: [] for s in slots}
    for sighting in sightings:
        if sighting.camera_id in by_camera:
            by_camera[sighting.camera_id].append(sighting)
    if not any(by_camera.values()):
        raise CalibrationError(
            "no camera saw the board in any frame; check the --board options (squares, "
            "dictionary) against the printed board and that the take shows it"
        )
    failures: dict[str, str] = {}
    intrinsics: dict[str, IntrinsicsResult] = {}
    for slot in slots:
        views = by_camera[slot.id]
        if not views:
            failures[slot.id] = "never saw the board; aim it at the volume or show it the board"
            continue
        try:
            intrinsics[slot.id] = calibrate_intrinsics(
                slot.id, views, spec, (slot.width, slot.height), options.intrinsics
            )
        except CameraCalibrationError as exc:
            failures[slot.id] = exc.reason
    _check_board_fits(intrinsics, options)

    poses: dict[str, list[BoardPose]] = {}
    for camera_id, lens in intrinsics.items():
        found = (board_pose(s, spec, lens.K, lens.dist) for s in lens.sightings)
        poses[camera_id] = [p for p in found if p is not None]
    floor_views = [cid for cid, ps in poses.items() if any(_on(p, floor_frame) for p in ps)]
    if not floor_views:
        raise CalibrationError(
            f"no calibrated camera saw the board in the floor frame {floor_frame}; the world "
            "frame needs the board lying face up on the floor where several cameras see it"
        )
    graph = build_pose_graph(poses, floor_frame, world_from_floor_board(spec, options.floor))
    for camera_id in graph.unreachable:
        failures[camera_id] = (
            "its board sightings share no frame with the cameras linked to the floor board"
        )

    camera_ids = [s.id for s in slots if s.id in graph.cameras]
    slot_by_id = {s.id: s for s in slots}
    cameras = [
        CameraModel(
            cid,
            slot_by_id[cid].width,
            slot_by_id[cid].height,
            intrinsics[cid].K,
            intrinsics[cid].dist,
            *graph.cameras[cid],
        )
        for cid in camera_ids
    ]
    frame_ids = sorted(graph.frames)
    used = [
        p.sighting
        for cid in camera_ids
        for p in poses[cid]
        if p.sighting.frame_index in graph.frames
    ]
    used = _drop_far_sightings(used, cameras, graph.frames, spec, options.gross_outlier_px)
    result, used = _adjust(cameras, graph.frames, frame_ids, used, spec, floor_frame, options)
    check_floor_frame(result.cameras, floor_frame)

    report = _report(
        slots, by_camera, intrinsics, failures, result, used, frame_ids, floor_frame, spec
    )
    frames = {
        f: (result.frame_rotations[k], result.frame_translations[k])
        for k, f in enumerate(frame_ids)
    }
    calibrated = {c.camera_id for c in report.calibrated}
    return CharucoCalibration(
        cameras=tuple(c for c in result.cameras if c.id in calibrated),
        report=report,
        frames=frames,
        bundle=result,
    )


def _on(pose: BoardPose, frame: int) -> bool:
    return pose.sighting.frame_index == frame


def _check_board_fits(intrinsics: dict[str, IntrinsicsResult], options: CharucoOptions) -> None:
    if not intrinsics:
        return
    median = float(np.median([r.rms_px for r in intrinsics.values()]))
    if median > options.max_board_rms_px:
        raise CalibrationError(
            f"the board spec does not fit the detected corners (median per-camera RMS "
            f"{median:.1f} px); check --squares, --square-mm/--marker-mm and the legacy pattern"
        )


def _observations(
    sightings: Sequence[Sighting],
    camera_index: dict[str, int],
    frame_index: dict[int, int],
    spec: BoardSpec,
) -> Observations:
    board = spec.corner_points()
    cams = np.concatenate([np.full(s.count, camera_index[s.camera_id]) for s in sightings])
    frames = np.concatenate([np.full(s.count, frame_index[s.frame_index]) for s in sightings])
    points = np.concatenate([board[s.corner_ids] for s in sightings])
    pixels = np.concatenate([s.corners for s in sightings])
    return Observations(cams, frames, points, pixels)


def _sighting_rms(residuals: np.ndarray, sightings: Sequence[Sighting]) -> np.ndarray:
    """RMS of each sighting's block of residual rows: (S,) float64."""
    bounds = np.cumsum([0] + [s.count for s in sightings])
    squared = np.sum(residuals**2, axis=1)
    return np.array(
        [math.sqrt(squared[a:b].mean()) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
    )


def _drop_far_sightings(
    sightings: list[Sighting],
    cameras: list[CameraModel],
    frames: dict[int, tuple[np.ndarray, np.ndarray]],
    spec: BoardSpec,
    limit_px: float,
) -> list[Sighting]:
    """Sightings the first guess already explains within ``limit_px`` (drops flipped poses)."""
    board = spec.corner_points()
    by_id = {c.id: c for c in cameras}
    keep = []
    for s in sightings:
        R, t = frames[s.frame_index]
        projected = by_id[s.camera_id].project(board[s.corner_ids] @ R.T + t)
        rms = math.sqrt(float(np.mean(np.sum((projected - s.corners) ** 2, axis=1))))
        if rms <= limit_px:
            keep.append(s)
    return keep


def _adjust(
    cameras: list[CameraModel],
    frames: dict[int, tuple[np.ndarray, np.ndarray]],
    frame_ids: list[int],
    sightings: list[Sighting],
    spec: BoardSpec,
    floor_frame: int,
    options: CharucoOptions,
) -> tuple[BundleResult, list[Sighting]]:
    """Two rounds: a plain least-squares adjustment from the pose-graph guess (it converges
    fast from far away), drop the sightings that still do not fit, then the robust one."""
    camera_index = {c.id: k for k, c in enumerate(cameras)}
    frame_index = {f: k for k, f in enumerate(frame_ids)}
    frame_R = np.stack([frames[f][0] for f in frame_ids])
    frame_t = np.stack([frames[f][1] for f in frame_ids])
    fixed = [frame_index[floor_frame]]
    obs = _observations(sightings, camera_index, frame_index, spec)
    plain = replace(options.bundle, loss="linear")
    first = bundle_adjust(cameras, frame_R, frame_t, obs, fixed, plain)
    rms = _sighting_rms(first.residuals, sightings)
    limit = max(options.outlier_rms_px, 4.0 * float(np.median(rms)))
    kept = [s for s, r in zip(sightings, rms, strict=True) if r <= limit]
    obs = _observations(kept, camera_index, frame_index, spec)
    final = bundle_adjust(
        list(first.cameras),
        first.frame_rotations,
        first.frame_translations,
        obs,
        fixed,
        options.bundle,
    )
    return final, kept


def _report(
    slots: Sequence[CameraSlot],
    detected: dict[str, list[Sighting]],
    intrinsics: dict[str, IntrinsicsResult],
    failures: dict[str, str],
    result: BundleResult,
    used: list[Sighting],
    frame_ids: list[int],
    floor_frame: int,
    spec: BoardSpec,
) -> CalibrationReport:
    camera_index = {c.id: k for k, c in enumerate(result.cameras)}
    frame_index = {f: k for k, f in enumerate(frame_ids)}
    obs = _observations(used, camera_index, frame_index, spec)
    residuals = result.residuals
    rows = []
    for slot in slots:
        views = detected[slot.id]
        mine = [s for s in used if s.camera_id == slot.id]
        reason = failures.get(slot.id, "")
        if not reason and not mine:
            reason = "none of its board sightings agreed with the rest of the rig"
        if reason:
            rows.append(
                CameraReport(slot.id, "failed", len(views), 0, 0, math.nan, math.nan, reason)
            )
            continue
        mask = obs.camera == camera_index[slot.id]
        rms = float(np.sqrt(np.mean(np.sum(residuals[mask] ** 2, axis=1))))
        rows.append(
            CameraReport(
                slot.id,
                "calibrated",
                len(views),
                len(mine),
                int(mask.sum()),
                rms,
                intrinsics[slot.id].rms_px,
            )
        )
    floor_cameras = len({s.camera_id for s in used if s.frame_index == floor_frame})
    return CalibrationReport(
        method="charuco",
        cameras=tuple(rows),
        frames=len(frame_ids),
        rms_px=result.rms_px(),
        floor_frame=floor_frame,
        floor_cameras=floor_cameras,
    )
