"""The 20-joint standard skeleton (Kinect v1 order): the one place the joint table lives."""

from __future__ import annotations

import enum

import numpy as np


class Joint(enum.IntEnum):
    HIP_CENTER = 0
    SPINE = 1
    SHOULDER_CENTER = 2
    HEAD = 3
    SHOULDER_LEFT = 4
    ELBOW_LEFT = 5
    WRIST_LEFT = 6
    HAND_LEFT = 7
    SHOULDER_RIGHT = 8
    ELBOW_RIGHT = 9
    WRIST_RIGHT = 10
    HAND_RIGHT = 11
    HIP_LEFT = 12
    KNEE_LEFT = 13
    ANKLE_LEFT = 14
    FOOT_LEFT = 15
    HIP_RIGHT = 16
    KNEE_RIGHT = 17
    ANKLE_RIGHT = 18
    FOOT_RIGHT = 19


N_JOINTS = len(Joint)
JOINT_NAMES: tuple[str, ...] = tuple(j.name.lower() for j in Joint)
PARENTS: np.ndarray = np.array(
    [-1, 0, 1, 2, 2, 4, 5, 6, 2, 8, 9, 10, 0, 12, 13, 14, 0, 16, 17, 18], dtype=np.int64
)
"""parents : (20,) int, -1 for the root."""

LEFT_ARM = (Joint.SHOULDER_LEFT, Joint.ELBOW_LEFT, Joint.WRIST_LEFT, Joint.HAND_LEFT)
RIGHT_ARM = (Joint.SHOULDER_RIGHT, Joint.ELBOW_RIGHT, Joint.WRIST_RIGHT, Joint.HAND_RIGHT)
LEFT_LEG = (Joint.HIP_LEFT, Joint.KNEE_LEFT, Joint.ANKLE_LEFT, Joint.FOOT_LEFT)
RIGHT_LEG = (Joint.HIP_RIGHT, Joint.KNEE_RIGHT, Joint.ANKLE_RIGHT, Joint.FOOT_RIGHT)

MIRROR: np.ndarray = np.arange(N_JOINTS)
"""mirror : (20,) int, index of each joint's left/right counterpart (itself on the midline)."""
for _left, _right in zip(LEFT_ARM + LEFT_LEG, RIGHT_ARM + RIGHT_LEG, strict=True):
    MIRROR[_left], MIRROR[_right] = _right, _left

BONES: tuple[tuple[int, int], ...] = tuple(
    (int(PARENTS[j]), j) for j in range(N_JOINTS) if PARENTS[j] >= 0
)
"""(parent, child) pairs, 19 bones."""
