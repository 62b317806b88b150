"""The ChArUco solver on synthetic sightings: pose graph, sparse bundle adjustment, world
frame and failure reports. The truth is the simulated rig's calibration; board corners are
projected through it, noised with a seeded generator, and the calibration is recovered."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from drivers.config import RigConfig, load_rig
from drivers.sim.calibration_take import (
    PrintedTarget,
    TargetPose,
    carried_poses,
    closeup_poses,
    floor_pose,
)
from stc_service.calibration.board import BoardSpec
from stc_service.calibration.bundle import (
    BundleOptions,
    Observations,
    _Layout,
    bundle_adjust,
    frame_pivots,
    reprojection_residuals,
)
from stc_service.calibration.camera_model import CameraModel, rotation_angle_deg
from stc_service.calibration.charuco import CameraSlot, CharucoOptions, calibrate_charuco
from stc_service.calibration.compare import aligned, compare_cameras
from stc_service.calibration.detect import Sighting
from stc_service.calibration.errors import CalibrationError
from stc_service.calibration.extrinsics import board_pose, build_pose_graph
from stc_service.calibration.rigio import models_from_rig
from stc_service.calibration.world import FloorPlacement, world_from_floor_board
from tests.rigs import SIM_50

BOARD = BoardSpec(7, 5, 0.28, 0.21, "DICT_4X4_50")
SECTOR = ("cam00", "cam12", "cam13", "cam25", "cam26", "cam39", "cam40", "cam49")


def _rig(ids: tuple[str, ...] = SECTOR) -> RigConfig:
    rig = load_rig(SIM_50, render_scale=0.25)
    return rig.model_copy(update={"cameras": tuple(rig.camera(i) for i in ids)})


def _target() -> PrintedTarget:
    return PrintedTarget(BOARD.image(200.0), *BOARD.size_m)


def _poses(
    rig: RigConfig, rng: np.random.Generator, carried: int, floor: FloorPlacement
) -> list[TargetPose]:
    target = _target()
    near = closeup_poses(rig.cameras, target, 2, rng)
    far = carried_poses(rig, target, carried, rng)
    return [*near, *far, floor_pose(target, floor.center_xy, floor.yaw_deg)]


def _sightings(
    cameras: list[CameraModel],
    poses: list[TargetPose],
    rng: np.random.Generator,
    noise_px: float = 0.2,
) -> list[Sighting]:
    """What a detector would report: corners in front of the printed face, inside the
    image, from boards not seen too obliquely, with Gaussian pixel noise."""
    board = BOARD.corner_points()
    out = []
    for k, pose in enumerate(poses):
        world = board @ pose.R.T + pose.t
        face_normal = -pose.R[:, 2]
        for cam in cameras:
            to_camera = cam.center - world.mean(axis=0)
            cos = float(face_normal @ to_camera / np.linalg.norm(to_camera))
            if cos < 0.25:
                continue
            depth = (world @ cam.R.T + cam.t)[:, 2]
            pixels = cam.project(world)
            inside = (
                (depth > 0.1)
                & (pixels[:, 0] > 2)
                & (pixels[:, 1] > 2)
                & (pixels[:, 0] < cam.width - 3)
                & (pixels[:, 1] < cam.height - 3)
            )
            if inside.sum() < 6:
                continue
            ids = np.flatnonzero(inside)
            noisy = pixels[ids] + rng.normal(0.0, noise_px, (len(ids), 2))
            out.append(Sighting(cam.id, k, ids, noisy))
    return out


@dataclass
class _Take:
    """A synthetic calibration take: the true cameras, the board's poses (the floor board
    last), what the cameras saw, and the generator that drew them (for what a test draws
    next)."""

    truth: list[CameraModel]
    poses: list[TargetPose]
    sightings: list[Sighting]
    rng: np.random.Generator

    @property
    def floor(self) -> int:
        return len(self.poses) - 1

    def observations(self) -> Observations:
        return _observations(self.sightings, self.truth, len(self.poses))

    def slots(self) -> list[CameraSlot]:
        return [CameraSlot(c.id, c.width, c.height) for c in self.truth]


def _take(
    seed: int,
    *,
    ids: tuple[str, ...] = SECTOR,
    carried: int = 14,
    noise_px: float = 0.2,
    floor: FloorPlacement | None = None,
) -> _Take:
    """The sector ``ids`` of the 50-camera rig seeing ``carried`` carried boards, close-ups
    and the floor board (at ``floor``, default the origin), with ``noise_px`` corner noise."""
    rig = _rig(ids)
    truth = models_from_rig(rig)
    rng = np.random.default_rng(seed)
    poses = _poses(rig, rng, carried, floor or FloorPlacement())
    return _Take(truth, poses, _sightings(truth, poses, rng, noise_px), rng)


def _assert_recovered(cameras: list[CameraModel], truth: list[CameraModel]) -> None:
    """Within what 0.2 px corner noise allows on this 8-camera sector of the rig: its world
    frame hangs on one floor board seen from one side (a few mm), the rig's own shape is
    tighter (measured over five seeds: direct centres <= 8.4 mm, aligned <= 2.2 mm,
    rotations <= 0.24 deg, focal lengths <= 0.13 %)."""
    direct = compare_cameras(cameras, truth)
    internal = compare_cameras(aligned(cameras, truth), truth)
    assert direct.worst("centre_m") < 0.012
    assert internal.worst("centre_m") < 0.0035
    assert direct.worst("rotation_deg") < 0.35
    assert direct.worst("focal_rel") < 0.005


def test_pose_graph_chains_cameras_exactly_from_noise_free_sightings() -> None:
    take = _take(1, noise_px=0.0)
    truth = take.truth
    by_id = {c.id: c for c in truth}
    board_poses = {
        c.id: [
            p
            for p in (
                board_pose(s, BOARD, c.K, c.dist) for s in take.sightings if s.camera_id == c.id
            )
            if p is not None
        ]
        for c in truth
    }
    graph = build_pose_graph(
        board_poses, take.floor, world_from_floor_board(BOARD, FloorPlacement(thickness_m=0.005))
    )
    assert not graph.unreachable
    for camera_id, (R, t) in graph.cameras.items():
        cam = by_id[camera_id]
        assert np.linalg.norm(-R.T @ t - cam.center) < 1e-4
        assert rotation_angle_deg(R, cam.R) < 1e-3


def _perturbed(cameras: list[CameraModel], rng: np.random.Generator) -> list[CameraModel]:
    out = []
    for cam in cameras:
        K = cam.K.copy()
        K[0, 0] *= 1 + rng.uniform(-0.03, 0.03)
        K[1, 1] = K[0, 0] * (1 + rng.uniform(-0.002, 0.002))
        K[:2, 2] += rng.uniform(-4, 4, 2)
        dist = cam.dist * rng.uniform(0.5, 1.5, 5)
        angle = rng.normal(0.0, math.radians(0.7), 3)
        from scipy.spatial.transform import Rotation

        R = Rotation.from_rotvec(angle).as_matrix() @ cam.R
        centre = cam.center + rng.normal(0.0, 0.03, 3)
        out.append(CameraModel(cam.id, cam.width, cam.height, K, dist, R, -R @ centre))
    return out


def _observations(
    sightings: list[Sighting], cameras: list[CameraModel], n_frames: int
) -> Observations:
    index = {c.id: k for k, c in enumerate(cameras)}
    board = BOARD.corner_points()
    return Observations(
        np.concatenate([np.full(s.count, index[s.camera_id]) for s in sightings]),
        np.concatenate([np.full(s.count, s.frame_index) for s in sightings]),
        np.concatenate([board[s.corner_ids] for s in sightings]),
        np.concatenate([s.corners for s in sightings]),
    )


def test_bundle_adjustment_recovers_the_rig_from_a_perturbed_start() -> None:
    take = _take(2)
    truth, poses, rng, floor = take.truth, take.poses, take.rng, take.floor
    obs = take.observations()
    start = _perturbed(truth, rng)
    frame_R = np.stack([p.R for p in poses])
    frame_t = np.stack([p.t for p in poses]) + rng.normal(0.0, 0.02, (len(poses), 3))
    frame_t[floor] = poses[floor].t  # the gauge: the floor board where it lies
    before = compare_cameras(start, truth)
    result = bundle_adjust(start, frame_R, frame_t, obs, [floor], BundleOptions(loss="linear"))
    assert before.worst("centre_m") > 0.02  # the start really was off
    assert result.rms_px() == pytest.approx(0.2 * math.sqrt(2), rel=0.2)
    _assert_recovered(list(result.cameras), truth)
    np.testing.assert_allclose(result.frame_translations[floor], poses[floor].t, atol=1e-12)


def test_robust_loss_keeps_outlier_corners_from_pulling_the_rig() -> None:
    take = _take(3, carried=8)
    truth, poses, rng = take.truth, take.poses, take.rng
    obs = take.observations()
    bad = rng.choice(len(obs), size=len(obs) // 40, replace=False)
    obs.pixels[bad] += rng.choice([-1.0, 1.0], (len(bad), 2)) * rng.uniform(6, 12, (len(bad), 2))
    frame_R = np.stack([p.R for p in poses])
    frame_t = np.stack([p.t for p in poses])
    floor = [take.floor]
    plain = bundle_adjust(truth, frame_R, frame_t, obs, floor, BundleOptions(loss="linear"))
    robust = bundle_adjust(truth, frame_R, frame_t, obs, floor, BundleOptions(loss="soft_l1"))
    plain_error = compare_cameras(list(plain.cameras), truth).worst("centre_m")
    robust_error = compare_cameras(list(robust.cameras), truth).worst("centre_m")
    _assert_recovered(list(robust.cameras), truth)
    assert robust_error < plain_error


def test_jacobian_sparsity_pattern_holds_every_nonzero_derivative() -> None:
    take = _take(4, ids=("cam12", "cam26", "cam40"), carried=4)
    truth, poses = take.truth, take.poses
    obs = take.observations()
    options = BundleOptions()
    layout = _Layout(len(truth), len(poses), [take.floor], options)
    from stc_service.calibration.bundle import _camera_table, _frame_table

    pivots = frame_pivots(obs, len(poses))
    cams = _camera_table(truth)
    frames = _frame_table(np.stack([p.R for p in poses]), np.stack([p.t for p in poses]), pivots)
    x0 = layout.pack(cams, frames)

    def f(x: np.ndarray) -> np.ndarray:
        return reprojection_residuals(*layout.unpack(x, cams, frames), pivots, obs).ravel()

    base = f(x0)
    dense = np.empty((len(base), len(x0)))
    for j in range(len(x0)):
        step = 1e-6 * max(1.0, abs(x0[j]))
        x = x0.copy()
        x[j] += step
        dense[:, j] = (f(x) - base) / step
    pattern = layout.sparsity(obs).toarray() > 0
    assert np.abs(dense[~pattern]).max() == 0.0
    # each observation's rows touch its camera's 14 free values (k3 held) and its frame's 6
    per_row = pattern.sum(axis=1)
    assert set(per_row.tolist()) <= {14, 14 + 6}
    # and it is not padded: only fy, cy (x rows) and fx, cx (y rows) are exact zeros in it
    assert (dense != 0).sum() > 0.85 * pattern.sum()


def test_charuco_route_calibrates_and_reports_the_cameras_it_cannot() -> None:
    take = _take(5)
    truth, sightings = take.truth, take.sightings
    # a camera only ever seen in frames no other camera saw
    own = [s for s in sightings if s.camera_id == truth[0].id][:6]
    extra = [Sighting("lonely", 1000 + k, s.corner_ids, s.corners) for k, s in enumerate(own)]
    slots = [*take.slots(), CameraSlot("lonely", 512, 272), CameraSlot("blind", 512, 272)]
    result = calibrate_charuco(
        slots,
        sightings + extra,
        BOARD,
        take.floor,
        CharucoOptions(floor=FloorPlacement(thickness_m=0.005)),
    )
    report = {c.camera_id: c for c in result.report.cameras}
    assert report["blind"].status == "failed" and "never saw the board" in report["blind"].reason
    assert report["lonely"].status == "failed" and "share no frame" in report["lonely"].reason
    assert {c.id for c in result.cameras} == {c.id for c in truth}
    assert result.report.rms_px < 0.5
    _assert_recovered(list(result.cameras), truth)
    for cam in result.report.calibrated:
        assert cam.used >= 4 and cam.rms_px < 0.5


def test_world_frame_follows_where_the_floor_board_lies() -> None:
    placement = FloorPlacement(center_xy=(0.4, -0.3), yaw_deg=30.0, thickness_m=0.005)
    take = _take(6, noise_px=0.1, floor=placement)
    truth, sightings, slots, floor = take.truth, take.sightings, take.slots(), take.floor
    right = calibrate_charuco(slots, sightings, BOARD, floor, CharucoOptions(floor=placement))
    _assert_recovered(list(right.cameras), truth)
    # told the board lies at the origin, the rig comes out moved by the same transform
    wrong = calibrate_charuco(
        slots, sightings, BOARD, floor, CharucoOptions(floor=FloorPlacement(thickness_m=0.005))
    )
    shift = np.array([c.center for c in wrong.cameras]) - np.array([c.center for c in truth])
    yaw = math.radians(-30.0)
    R = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
    expected = (np.array([c.center for c in truth]) - [0.4, -0.3, 0.0]) @ R.T
    moved = expected - np.array([c.center for c in truth])
    np.testing.assert_allclose(shift, moved, atol=0.006)


def test_no_sightings_at_all_is_a_clear_error() -> None:
    slots = [CameraSlot("cam00", 512, 272)]
    with pytest.raises(CalibrationError, match="no camera saw the board"):
        calibrate_charuco(slots, [], BOARD, 0)


def test_floor_frame_nobody_saw_is_a_clear_error() -> None:
    take = _take(7)
    sightings = [s for s in take.sightings if s.frame_index != take.floor]
    with pytest.raises(CalibrationError, match="floor frame"):
        calibrate_charuco(take.slots(), sightings, BOARD, take.floor)
