"""Joint positions -> a fixed-length skeleton driven by joint rotations (for BVH and glTF).

Animation formats store one rest skeleton and, per frame, a rotation per joint. This module
builds both from world positions, in world axes (metres, +z up):

* **Rest skeleton.** One length per bone: the median over frames. Rest directions: a T-pose
  facing +y (subject's left = -x), arms out sideways, legs straight down, feet forward, spine
  and neck up; or an A-pose (``rest_pose="a"``): the same with the arms 45 degrees down. The
  shape of the pelvis (spine and hips seen from hip_center) and of the shoulder girdle (head
  and shoulders seen from shoulder_center) is the median of the take, measured in the body
  frames below.
* **Body frames.** hip_center turns with the pelvis: x from the left to the right hip, z towards
  the spine (made orthogonal to x), y = z x x (forward). shoulder_center turns with the thorax
  the same way, from the shoulders and the spine -> shoulder_center direction.
* **Bones.** A joint with one child turns by the smallest rotation ("swing") that takes its bone
  from where the parent's frame carries it to where the frame's joints put it; the twist about
  the bone is inherited from the parent, so it is continuous along the chain and never flips
  while a bone stays away from pointing opposite to its rest direction. Leaf joints (head,
  hands, feet) keep their parent's rotation.
* **Branches.** hip_center and shoulder_center have three children each. One rotation cannot
  aim three bones, so each child has its own *branch frame*: the body frame swung onto that
  bone. BVH writes a branch frame as a zero-offset helper joint (like the CMU mocap
  ``LHipJoint``); glTF writes it as an animated translation of the child.

Forward kinematics of the result puts each joint at its parent + median length x measured bone
direction; with constant bone lengths that is the input itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stc_service.export.checks import ExportError
from stc_service.export.options import RestPose
from stc_service.skeleton.joints import JOINT_NAMES, N_JOINTS, PARENTS, Joint

CHILDREN: tuple[tuple[int, ...], ...] = tuple(
    tuple(int(c) for c in np.flatnonzero(np.equal(PARENTS, j))) for j in range(N_JOINTS)
)
"""children : for each joint, the joints whose parent it is."""
BRANCHING: tuple[int, ...] = tuple(j for j in range(N_JOINTS) if len(CHILDREN[j]) > 1)
"""The joints with several children (hip_center, shoulder_center)."""

_CHAIN_REST_DIRECTIONS: dict[Joint, tuple[float, float, float]] = {
    Joint.SHOULDER_CENTER: (0.0, 0.0, 1.0),
    Joint.ELBOW_LEFT: (-1.0, 0.0, 0.0),
    Joint.WRIST_LEFT: (-1.0, 0.0, 0.0),
    Joint.HAND_LEFT: (-1.0, 0.0, 0.0),
    Joint.ELBOW_RIGHT: (1.0, 0.0, 0.0),
    Joint.WRIST_RIGHT: (1.0, 0.0, 0.0),
    Joint.HAND_RIGHT: (1.0, 0.0, 0.0),
    Joint.KNEE_LEFT: (0.0, 0.0, -1.0),
    Joint.ANKLE_LEFT: (0.0, 0.0, -1.0),
    Joint.FOOT_LEFT: (0.0, 1.0, 0.0),
    Joint.KNEE_RIGHT: (0.0, 0.0, -1.0),
    Joint.ANKLE_RIGHT: (0.0, 0.0, -1.0),
    Joint.FOOT_RIGHT: (0.0, 1.0, 0.0),
}
"""T-pose direction of the bone parent -> joint, for joints whose parent has one child."""

A_POSE_ARM_DROP_DEGREES = 45.0
_ARM_JOINTS = (
    Joint.ELBOW_LEFT,
    Joint.WRIST_LEFT,
    Joint.HAND_LEFT,
    Joint.ELBOW_RIGHT,
    Joint.WRIST_RIGHT,
    Joint.HAND_RIGHT,
)


def chain_rest_directions(rest_pose: RestPose) -> dict[Joint, tuple[float, float, float]]:
    """Rest direction of each bone whose parent has one child, for a T- or A-pose."""
    directions = dict(_CHAIN_REST_DIRECTIONS)
    if rest_pose == "a":
        drop = np.radians(A_POSE_ARM_DROP_DEGREES)
        for joint in _ARM_JOINTS:
            side = directions[joint][0]
            directions[joint] = (side * float(np.cos(drop)), 0.0, -float(np.sin(drop)))
    return directions


_BODY_FRAME_JOINTS: dict[int, tuple[Joint, Joint, Joint, Joint]] = {
    Joint.HIP_CENTER: (Joint.HIP_LEFT, Joint.HIP_RIGHT, Joint.HIP_CENTER, Joint.SPINE),
    Joint.SHOULDER_CENTER: (
        Joint.SHOULDER_LEFT,
        Joint.SHOULDER_RIGHT,
        Joint.SPINE,
        Joint.SHOULDER_CENTER,
    ),
}
"""(left, right, lower, upper): x runs left -> right, z runs lower -> upper."""

_TINY = 1e-9


@dataclass(frozen=True)
class RestSkeleton:
    """bone_lengths : (20,) float, metres, bone parent(j) -> j (0 for the root)
    directions : (20, 3) float, unit rest direction of that bone in world axes (root: zeros)
    root_height : float, median hip_center height above the floor, metres
    """

    bone_lengths: np.ndarray
    directions: np.ndarray
    root_height: float

    @property
    def offsets(self) -> np.ndarray:
        """offsets : (20, 3) float, rest vector parent(j) -> j, metres."""
        return self.bone_lengths[:, None] * self.directions

    def positions(self) -> np.ndarray:
        """positions : (20, 3) float, the rest pose with hip_center at (0, 0, root_height)."""
        points = np.zeros((N_JOINTS, 3))
        points[0] = (0.0, 0.0, self.root_height)
        for j in range(1, N_JOINTS):
            points[j] = points[PARENTS[j]] + self.offsets[j]
        return points


@dataclass(frozen=True)
class JointRotations:
    """A fixed-length skeleton posed by rotations, world axes.

    root_positions : (T, 3) float, hip_center, metres
    rotations : (T, 20, 3, 3) float, each joint's frame (rest -> frame); it aims the joint's
        only bone, or is the body frame of a branching joint
    branch_rotations : (T, 20, 3, 3) float, the frame that aims bone parent(j) -> j: the
        parent's rotation, or for children of a branching joint their own branch frame
        (root: identity)
    """

    rest: RestSkeleton
    root_positions: np.ndarray
    rotations: np.ndarray
    branch_rotations: np.ndarray

    @property
    def n_frames(self) -> int:
        return int(self.root_positions.shape[0])

    def joint_positions(self) -> np.ndarray:
        """joints : (T, 20, 3) float, forward kinematics of the rest skeleton, metres."""
        joints = np.empty((self.n_frames, N_JOINTS, 3))
        joints[:, 0] = self.root_positions
        offsets = self.rest.offsets
        for j in range(1, N_JOINTS):
            joints[:, j] = joints[:, PARENTS[j]] + self.branch_rotations[:, j] @ offsets[j]
        return joints


def _unit(vectors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(unit vectors, norms) of vectors : (..., 3)."""
    norms = np.linalg.norm(vectors, axis=-1)
    return vectors / np.maximum(norms, _TINY)[..., None], norms


def swing(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """rotations : (T, 3, 3), the smallest rotation taking unit a : (T, 3) onto unit b : (T, 3).

    Where b is opposite to a the axis is any direction perpendicular to a (a half turn).
    """
    cross = np.cross(a, b)
    cos = np.einsum("ti,ti->t", a, b)
    sin = np.linalg.norm(cross, axis=1)
    axis = cross / np.maximum(sin, _TINY)[:, None]
    opposite = sin < 1e-12
    if opposite.any():
        helper = np.where(np.abs(a[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        axis[opposite] = _unit(np.cross(a, helper))[0][opposite]
    angle = np.arctan2(sin, cos)
    return axis_angle_matrices(axis, angle)


def axis_angle_matrices(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """rotations : (T, 3, 3) about unit axis : (T, 3) by angle : (T,) radians (Rodrigues)."""
    k = np.zeros((axis.shape[0], 3, 3))
    k[:, 0, 1], k[:, 0, 2] = -axis[:, 2], axis[:, 1]
    k[:, 1, 0], k[:, 1, 2] = axis[:, 2], -axis[:, 0]
    k[:, 2, 0], k[:, 2, 1] = -axis[:, 1], axis[:, 0]
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


def _body_frames(joints: np.ndarray, frame_indices: np.ndarray) -> dict[int, np.ndarray]:
    """frames : {branching joint: (T, 3, 3)}, columns = (right, forward, up) in world axes."""
    frames: dict[int, np.ndarray] = {}
    for joint, (left, right, lower, upper) in _BODY_FRAME_JOINTS.items():
        x, across = _unit(joints[:, right] - joints[:, left])
        up = joints[:, upper] - joints[:, lower]
        z, height = _unit(up - np.einsum("ti,ti->t", up, x)[:, None] * x)
        bad = (across < 1e-6) | (height < 1e-6)
        if bad.any():
            frame = int(frame_indices[np.flatnonzero(bad)[0]])
            raise ExportError(
                f"frame {frame}: {JOINT_NAMES[left]}, {JOINT_NAMES[right]}, "
                f"{JOINT_NAMES[lower]} and {JOINT_NAMES[upper]} do not span a body frame "
                "(coincident or collinear joints); check that skeleton for a failed frame"
            )
        frames[joint] = np.stack([x, np.cross(z, x), z], axis=2)
    return frames


def solve_joint_rotations(
    joints: np.ndarray, frame_indices: np.ndarray, rest_pose: RestPose = "t"
) -> JointRotations:
    """Fit the rest skeleton and per-frame rotations to complete joint positions.

    joints : (T, 20, 3) float, world metres, finite, T >= 1
    frame_indices : (T,) int, only used to name frames in errors
    rest_pose : "t" or "a", the rest directions of the arm bones
    """
    if joints.shape[0] == 0 or not np.isfinite(joints).all():
        raise ExportError("joint rotations need at least one frame and every joint present")
    n_frames = joints.shape[0]
    bones, lengths = _unit(joints - joints[:, np.maximum(PARENTS, 0)])
    bone_lengths = np.median(lengths, axis=0)
    bone_lengths[0] = 0.0
    short = [JOINT_NAMES[j] for j in range(1, N_JOINTS) if bone_lengths[j] < 1e-6]
    if short:
        raise ExportError(
            f"bones ending at {', '.join(short)} have zero median length: the skeleton is "
            "degenerate (joints on top of each other); check the skeleton before exporting"
        )
    body = _body_frames(joints, frame_indices)

    directions = np.zeros((N_JOINTS, 3))
    for joint in BRANCHING:
        for child in CHILDREN[joint]:
            in_body = np.einsum("tij,ti->tj", body[joint], bones[:, child])
            directions[child] = _unit(np.median(in_body, axis=0))[0]
    for child, direction in chain_rest_directions(rest_pose).items():
        directions[child] = direction
    if (np.linalg.norm(directions[1:], axis=1) < 0.5).any():  # pragma: no cover - table guard
        raise AssertionError("every bone needs a rest direction")

    rotations = np.empty((n_frames, N_JOINTS, 3, 3))
    branch = np.empty((n_frames, N_JOINTS, 3, 3))
    branch[:, 0] = np.eye(3)
    for j in range(N_JOINTS):
        if j > 0:
            parent = int(PARENTS[j])
            branch[:, j] = rotations[:, parent]
            if parent in BRANCHING:
                carried = branch[:, j] @ directions[j]
                target = np.where(lengths[:, j, None] > _TINY, bones[:, j], carried)
                branch[:, j] = swing(carried, target) @ branch[:, j]
        if j in BRANCHING:
            rotations[:, j] = body[j]
        elif CHILDREN[j]:
            (child,) = CHILDREN[j]
            carried = branch[:, j] @ directions[child]
            target = np.where(lengths[:, child, None] > _TINY, bones[:, child], carried)
            rotations[:, j] = swing(carried, target) @ branch[:, j]
        else:
            rotations[:, j] = branch[:, j]
    rest = RestSkeleton(bone_lengths, directions, float(np.median(joints[:, 0, 2])))
    return JointRotations(rest, joints[:, 0].copy(), rotations, branch)
