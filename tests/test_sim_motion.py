"""Motions of the simulated body: keyframe interpolation, procedural actions, BVH retargeting."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from drivers.sim.actions import ACTIONS, make_action
from drivers.sim.body import BODY_SHAPES, GT_JOINT_NAMES, BodyModel, load_body_asset
from drivers.sim.bvh import (
    BvhFormatError,
    BvhRetargetError,
    naming_style_of,
    parse_bvh,
    parse_bvh_text,
    retarget,
)
from drivers.sim.motion import Motion, axis_angle, swing_rotation

BVH_DIR = Path(__file__).resolve().parents[2] / "shared" / "data" / "bvh"
needs_bvh = pytest.mark.skipif(
    not (BVH_DIR / "01_01.bvh").is_file(),
    reason=f"CMU BVH files not found at {BVH_DIR} (CI keeps ../shared beside the clone)",
)
CMU_FRAMES = {
    "131_01": 994,
    "131_03": 1102,
    "01_01": 2752,
    "10_01": 802,
    "10_03": 363,
    "11_01": 598,
}
CMU_JOINTS = {"131_01": 31, "131_03": 31, "01_01": 31, "10_01": 43, "10_03": 43, "11_01": 43}
CMU_STYLES = {"131": "3ds Max", "01_": "MotionBuilder", "10_": "Poser", "11_": "Poser"}
VOLUME_HALF_WIDTH_M = 1.0
VOLUME_HEIGHT_M = 2.3


@pytest.fixture(scope="module")
def bodies() -> dict[str, BodyModel]:
    asset = load_body_asset()
    return {name: BodyModel(asset, shape) for name, shape in BODY_SHAPES.items()}


def _joint(name: str) -> int:
    return GT_JOINT_NAMES.index(name)


def _angle_deg(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Angle at b (N,) of the triangles a-b-c, points (N, 3)."""
    u, v = a - b, c - b
    cosine = np.einsum("ni,ni->n", u, v) / np.linalg.norm(u, axis=1) / np.linalg.norm(v, axis=1)
    return np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0)))


def _batch(body: BodyModel, motion: Motion, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Joints (N, 20, 3) and the lowest sole point (N,) at the given times."""
    roots, rotations = motion.sample(times)
    global_rotations, heads = body.forward_kinematics(rotations, roots)
    soles = body.skin_points(global_rotations, heads, body.sole_vertex_indices())
    return body.joints_of(global_rotations, heads), soles[..., 2].min(axis=-1)


# --- rotations and keyframes -------------------------------------------------------------


def test_swing_rotation_turns_one_direction_into_another() -> None:
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    rotation = swing_rotation(a, b)
    turned = np.einsum("nij,nj->ni", rotation, a / np.linalg.norm(a, axis=1, keepdims=True))
    np.testing.assert_allclose(turned, b / np.linalg.norm(b, axis=1, keepdims=True), atol=1e-12)
    opposite = swing_rotation(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -2.0]))
    np.testing.assert_allclose(opposite @ [0.0, 0.0, 1.0], [0.0, 0.0, -1.0], atol=1e-12)


def test_motion_interpolates_slerp_and_root_linearly() -> None:
    rotations = np.broadcast_to(np.eye(3), (2, 4, 3, 3)).copy()
    rotations[1, 2] = axis_angle(np.array([0.0, 0.0, 1.0]), math.pi / 2)
    roots = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 0.0]])
    motion = Motion.from_frames("test", 10.0, roots, rotations)
    assert motion.duration_s == pytest.approx(0.1)
    assert list(motion.animated_bones) == [2]
    halfway = motion.pose_at(0.05)
    np.testing.assert_allclose(halfway.root_translation, [0.5, 1.0, 0.0])
    np.testing.assert_allclose(
        halfway.rotations[2], axis_angle(np.array([0.0, 0.0, 1.0]), math.pi / 4), atol=1e-12
    )
    np.testing.assert_allclose(halfway.rotations[[0, 1, 3]], np.broadcast_to(np.eye(3), (3, 3, 3)))
    # held at the ends unless it loops
    np.testing.assert_allclose(motion.pose_at(5.0).root_translation, [1.0, 2.0, 0.0])
    np.testing.assert_allclose(motion.pose_at(-1.0).root_translation, [0.0, 0.0, 0.0])
    looped = Motion.from_frames("loop", 10.0, roots, rotations, loop=True)
    np.testing.assert_allclose(looped.pose_at(0.125).root_translation, [0.25, 0.5, 0.0])
    with pytest.raises(ValueError, match="finite"):
        motion.pose_at(math.nan)


# --- procedural actions ------------------------------------------------------------------


def test_unknown_action_lists_the_valid_ones(bodies: dict[str, BodyModel]) -> None:
    with pytest.raises(ValueError, match="arm-stretch, walk, squat"):
        make_action("moonwalk", bodies["default"])


@pytest.mark.parametrize("shape", sorted(BODY_SHAPES))
@pytest.mark.parametrize("action", ACTIONS)
def test_action_stays_in_the_volume_with_feet_on_the_floor(
    bodies: dict[str, BodyModel], action: str, shape: str
) -> None:
    body = bodies[shape]
    motion = make_action(action, body)
    assert 2.0 <= motion.duration_s <= 8.0
    times = np.linspace(0.0, motion.duration_s, 25)
    extent_low, extent_high = np.full(3, np.inf), np.full(3, -np.inf)
    sole_heights = []
    soles = body.sole_vertex_indices()
    for t in times:
        vertices = body.pose(motion.pose_at(float(t))).vertices
        assert np.isfinite(vertices).all()
        extent_low = np.minimum(extent_low, vertices.min(axis=0))
        extent_high = np.maximum(extent_high, vertices.max(axis=0))
        sole_heights.append(vertices[soles, 2].min())
    assert (extent_low[:2] > -VOLUME_HALF_WIDTH_M).all()
    assert (extent_high[:2] < VOLUME_HALF_WIDTH_M).all()
    assert extent_high[2] < VOLUME_HEIGHT_M
    assert extent_low[2] > -0.01, "the feet sink into the floor"
    assert max(sole_heights) < 0.01, "the body floats above the floor"
    # the cycle loops: it ends in the pose it starts with
    first, last = body.pose(motion.pose_at(0.0)), body.pose(motion.pose_at(motion.duration_s))
    np.testing.assert_allclose(first.vertices, last.vertices, atol=1e-6)


def test_arm_stretch_goes_overhead_and_out_sideways(bodies: dict[str, BodyModel]) -> None:
    body = bodies["default"]
    motion = make_action("arm-stretch", body)
    joints, _ = _batch(body, motion, motion.frame_times(30.0))
    hand_up = joints[:, _joint("hand_left"), 2] - joints[:, _joint("head"), 2]
    assert hand_up[0] < -0.4 and hand_up.max() > 0.2  # from the sides to overhead
    overhead = int(np.argmax(hand_up))
    shoulder_rest = body.rest_joints[_joint("shoulder_left"), 2]
    assert joints[overhead, _joint("shoulder_left"), 2] > shoulder_rest + 0.01  # shrugged
    # at some point the arms are straight out sideways, at shoulder height
    sideways = (
        np.abs(joints[:, _joint("wrist_right"), 2] - joints[:, _joint("shoulder_right"), 2]) < 0.03
    )
    reach = joints[:, _joint("wrist_right"), 0] - joints[:, _joint("shoulder_right"), 0]
    assert sideways.any() and reach[sideways].max() > 0.45
    slower = make_action("arm-stretch", body, speed=0.5)
    assert slower.duration_s == pytest.approx(2 * motion.duration_s, abs=0.05)


def test_walk_moves_along_y_with_planted_feet(bodies: dict[str, BodyModel]) -> None:
    body = bodies["default"]
    motion = make_action("walk", body)
    times = motion.frame_times()
    joints, _ = _batch(body, motion, times)
    hip_y = joints[:, _joint("hip_center"), 1]
    assert np.ptp(hip_y) > 0.8
    assert np.abs(joints[:, _joint("hip_center"), 0]).max() < 0.01
    ankle_rest = body.rest_joints[_joint("ankle_left"), 2]
    for side in ("left", "right"):
        ankle = joints[:, _joint(f"ankle_{side}")]
        planted = (ankle[:-1, 2] < ankle_rest + 1e-3) & (ankle[1:, 2] < ankle_rest + 1e-3)
        slide = np.linalg.norm(np.diff(ankle[:, :2], axis=0), axis=1)[planted]
        assert planted.mean() > 0.4 and slide.max() < 1e-3, f"the {side} foot slides"
        knee = _angle_deg(
            ankle, joints[:, _joint(f"knee_{side}")], joints[:, _joint(f"hip_{side}")]
        )
        assert knee.min() < 150  # the swinging leg bends


def test_squat_goes_down_and_comes_back(bodies: dict[str, BodyModel]) -> None:
    body = bodies["tall-male"]
    motion = make_action("squat", body)
    joints, _ = _batch(body, motion, motion.frame_times(30.0))
    drop = body.rest_joints[_joint("hip_center"), 2] - joints[:, _joint("hip_center"), 2]
    assert drop[0] == pytest.approx(0.0, abs=1e-9) and drop.max() > 0.25
    knee = _angle_deg(
        joints[:, _joint("hip_left")],
        joints[:, _joint("knee_left")],
        joints[:, _joint("ankle_left")],
    )
    assert knee.min() < 110
    feet = joints[:, [_joint("ankle_left"), _joint("ankle_right")]]
    np.testing.assert_allclose(feet, np.broadcast_to(feet[0], feet.shape), atol=1e-9)


# --- BVH parsing ---------------------------------------------------------------------------

_SMALL_BVH = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Chest
  {
    OFFSET 0 2 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    End Site
    {
      OFFSET 0 1 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.5
1 2 3 0 0 0 0 0 0
0 0 0 90 0 0 90 0 90
"""


def test_parser_composes_euler_channels_in_file_order() -> None:
    clip = parse_bvh_text(_SMALL_BVH)
    assert clip.joint_names == ("Hips", "Chest") and list(clip.parents) == [-1, 0]
    assert clip.n_frames == 2 and clip.fps == 2.0
    assert clip.channels[1] == ("Xrotation", "Yrotation", "Zrotation")
    np.testing.assert_allclose(clip.end_sites[1], [0, 1, 0])
    rotations, positions = clip.global_transforms()
    np.testing.assert_allclose(positions[0], [[1, 2, 3], [1, 4, 3]], atol=1e-12)
    # frame 1: the root turns 90 deg about z, so the chest offset (0, 2, 0) points to -x
    np.testing.assert_allclose(positions[1, 1], [-2, 0, 0], atol=1e-12)
    # chest local = Rx(90) @ Rz(90); its End Site (0, 1, 0) -> Rz_root Rx Rz (0, 1, 0)
    rz = axis_angle(np.array([0.0, 0.0, 1.0]), math.pi / 2)
    rx = axis_angle(np.array([1.0, 0.0, 0.0]), math.pi / 2)
    np.testing.assert_allclose(rotations[1, 1], rz @ rx @ rz, atol=1e-12)


def test_parser_reports_truncated_files() -> None:
    with pytest.raises(BvhFormatError, match="truncated"):
        parse_bvh_text(_SMALL_BVH.replace("0 0 0 90 0 0 90 0 90\n", ""))
    with pytest.raises(BvhFormatError, match="expected 'HIERARCHY'"):
        parse_bvh_text("MOTION\n")
    with pytest.raises(BvhRetargetError, match="LeftHip"):
        naming_style_of(parse_bvh_text(_SMALL_BVH))


@needs_bvh
@pytest.mark.parametrize("name", sorted(CMU_FRAMES))
def test_parser_reads_the_cmu_files(name: str) -> None:
    clip = parse_bvh(BVH_DIR / f"{name}.bvh")
    assert clip.n_frames == CMU_FRAMES[name]
    assert clip.fps == 120.0
    assert len(clip.joint_names) == CMU_JOINTS[name]
    assert np.isfinite(clip.local_rotations).all()
    style = naming_style_of(clip)
    assert CMU_STYLES[name[:3]] in style.name


# --- retargeting ---------------------------------------------------------------------------


@needs_bvh
@pytest.mark.parametrize("name", sorted(CMU_FRAMES))
def test_retargeted_clip_keeps_bone_lengths_feet_and_knees(
    bodies: dict[str, BodyModel], name: str
) -> None:
    body = bodies["default"]
    clip = parse_bvh(BVH_DIR / f"{name}.bvh")
    motion = retarget(clip, body, name=name)
    assert motion.n_frames == clip.n_frames and motion.duration_s == pytest.approx(clip.duration_s)
    frames = np.arange(0, clip.n_frames, 6)
    joints, soles = _batch(body, motion, frames / clip.fps)
    assert np.isfinite(joints).all()
    # the rig's own bone lengths, in every frame
    for child, parent in (
        (_joint("knee_left"), _joint("hip_left")),
        (_joint("elbow_right"), _joint("shoulder_right")),
    ):
        rest = np.linalg.norm(body.rest_joints[child] - body.rest_joints[parent])
        np.testing.assert_allclose(
            np.linalg.norm(joints[:, child] - joints[:, parent], axis=1), rest
        )
    # standing or stepping: the soles are at the floor; the jumps leave it only for a while
    assert soles.min() > -0.03
    assert np.mean(np.abs(soles) < 0.03) > 0.6
    # the knee flexion follows the source
    _, positions = clip.global_transforms(frames)
    style = naming_style_of(clip)
    for side, leg in (("Left", style.leg), ("Right", style.leg_right)):
        hip, knee, ankle = (clip.joint_index(n) for n in leg)
        source = _angle_deg(positions[:, hip], positions[:, knee], positions[:, ankle])
        lower = side.lower()
        ours = _angle_deg(
            joints[:, _joint(f"hip_{lower}")],
            joints[:, _joint(f"knee_{lower}")],
            joints[:, _joint(f"ankle_{lower}")],
        )
        assert np.ptp(source) > 30
        assert np.corrcoef(source, ours)[0, 1] > 0.9


@needs_bvh
def test_retargeted_clip_starts_at_the_origin_facing_plus_y(bodies: dict[str, BodyModel]) -> None:
    body = bodies["short-slim"]
    clip = parse_bvh(BVH_DIR / "131_01.bvh")
    for start_s in (0.0, 3.0):
        motion = retarget(clip, body, start_s=start_s)
        joints, _ = _batch(body, motion, np.array([0.0]))
        hips = joints[0, [_joint("hip_left"), _joint("hip_right")]]
        np.testing.assert_allclose(hips.mean(axis=0)[:2], 0.0, atol=1e-9)
        left = hips[0] - hips[1]
        assert left[0] < 0 and abs(left[1]) < 1e-9  # left at -x: facing +y
    with pytest.raises(ValueError, match="outside the clip"):
        retarget(clip, body, start_s=100.0)
