"""The simulated calibration take: the board is filmed through the rig's real camera model,
so detected corners land where the true calibration projects the board's corners."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from drivers.config import RigConfig, load_rig
from drivers.sim.calibration_take import (
    BoardTake,
    CalibrationTakeError,
    PrintedTarget,
    TakeOptions,
    TargetPose,
    floor_pose,
)
from stc_service.calibration.board import BoardSpec
from stc_service.calibration.detect import BoardDetector
from tests.rigs import SIM_50

BOARD = BoardSpec(7, 5, 0.28, 0.21, "DICT_4X4_50")


def _rig(ids: tuple[str, ...]) -> RigConfig:
    rig = load_rig(SIM_50, render_scale=0.25)
    return rig.model_copy(update={"cameras": tuple(rig.camera(i) for i in ids)})


def _target() -> PrintedTarget:
    return PrintedTarget(BOARD.image(400.0), *BOARD.size_m)


def _corner_errors(take: BoardTake, frames: range) -> np.ndarray:
    """Detected minus truly projected corner positions over frames: (N, 2) pixels."""
    detector = BoardDetector(BOARD)
    board = BOARD.corner_points()
    errors = []
    for k in frames:
        pose = take.poses[k]
        for camera_id, image in take.frame(k).items():
            sighting = detector.detect(image, camera_id, k).sighting
            if sighting is None:
                continue
            cam = take.rig.camera(camera_id)
            world = board[sighting.corner_ids] @ pose.R.T + pose.t
            rvec, _ = cv2.Rodrigues(cam.R_array)
            projected, _ = cv2.projectPoints(world, rvec, cam.t_array, cam.K_array, cam.dist_array)
            errors.append(sighting.corners - projected.reshape(-1, 2))
    return np.concatenate(errors) if errors else np.zeros((0, 2))


def test_floor_pose_lies_face_up_on_the_floor_at_the_origin() -> None:
    target = _target()
    pose = floor_pose(target)
    corners = pose.corners(target)
    np.testing.assert_allclose(corners[:, 2], target.thickness_m)
    np.testing.assert_allclose(corners.mean(axis=0)[:2], 0.0, atol=1e-12)
    np.testing.assert_allclose(pose.R[:, 0], [1, 0, 0], atol=1e-12)  # image right = world +x
    np.testing.assert_allclose(pose.R[:, 1], [0, -1, 0], atol=1e-12)  # image down = world -y
    assert np.linalg.det(pose.R) == pytest.approx(1.0)


def test_take_frames_are_close_ups_then_carried_then_floor() -> None:
    rig = _rig(("cam12", "cam26"))
    take = BoardTake(rig, _target(), TakeOptions(carried_poses=5, closeups_per_camera=2))
    assert take.frame_count == 2 * 2 + 5 + 1 and take.floor_frame == take.frame_count - 1
    assert take.poses[-1].on_floor and not any(p.on_floor for p in take.poses[:-1])
    distances = [
        np.linalg.norm(take.poses[k].corners(take.target).mean(axis=0) - rig.cameras[k // 2].center)
        for k in range(4)
    ]
    assert max(distances) < 2.6  # each close-up sits in front of its own camera
    lows = [p.corners(take.target)[:, 2].min() for p in take.poses[:-1]]
    assert min(lows) >= 0.05 - 1e-9  # carried boards never go through the floor
    with pytest.raises(CalibrationTakeError):
        take.frame(take.frame_count)


def test_detected_corners_land_where_the_true_calibration_projects_them() -> None:
    rig = _rig(("cam12", "cam26", "cam40"))
    take = BoardTake(rig, _target(), TakeOptions(carried_poses=4, closeups_per_camera=1, seed=1))
    errors = _corner_errors(take, range(take.frame_count))
    assert len(errors) > 100
    rms = float(np.sqrt(np.mean(np.sum(errors**2, axis=1))))
    assert rms < 0.35
    assert np.abs(errors.mean(axis=0)).max() < 0.08  # no half-pixel or distortion bias
    assert np.abs(errors).max() < 1.5


def test_supersampled_take_keeps_the_pixel_convention() -> None:
    rig = _rig(("cam12",))
    take = BoardTake(
        rig, _target(), TakeOptions(carried_poses=1, closeups_per_camera=3, supersampling=2)
    )
    errors = _corner_errors(take, range(3))
    assert len(errors) > 30
    assert np.abs(errors.mean(axis=0)).max() < 0.08
    assert float(np.sqrt(np.mean(np.sum(errors**2, axis=1)))) < 0.3


def test_the_back_of_the_board_shows_no_markers() -> None:
    rig = _rig(("cam12",))
    cam = rig.cameras[0]
    target = _target()
    take = BoardTake(rig, target, TakeOptions(carried_poses=1, closeups_per_camera=1))
    front = take.poses[0]
    # the same board turned around its vertical axis: the camera now sees its back
    flip = np.diag([-1.0, 1.0, -1.0])
    centre = front.corners(target).mean(axis=0)
    R = front.R @ flip
    t = centre - R @ np.array([target.width_m / 2, target.height_m / 2, 0.0])
    take.poses = (TargetPose(R, t), front)
    detector = BoardDetector(BOARD)
    assert detector.detect(take.frame(1)[cam.id]).sighting is not None
    back = detector.detect(take.frame(0)[cam.id])
    assert back.sighting is None and back.marker_count == 0


def test_take_images_are_deterministic_for_a_seed() -> None:
    rig = _rig(("cam26",))
    options = TakeOptions(carried_poses=1, closeups_per_camera=0, seed=4)
    a = BoardTake(rig, _target(), options).frame(0)["cam26"]
    b = BoardTake(rig, _target(), options).frame(0)["cam26"]
    c = BoardTake(rig, _target(), options.model_copy(update={"seed": 5})).frame(0)["cam26"]
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
