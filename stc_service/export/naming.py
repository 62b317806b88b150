"""Bone-name presets for BVH and glTF, so that animation tools map the skeleton by themselves.

The 20 joints and the six zero-offset branch helpers of the BVH hierarchy (``bvh.py``: the
frames that aim the bones leaving hip_center and shoulder_center) get names from one preset:

* ``stc``: the joint table's names; helpers ``<child>_branch``.
* ``humanik``: the HumanIK / Mixamo characterisation names (Hips, Spine, Spine1, Spine2, Neck,
  Head, LeftShoulder, LeftArm, LeftForeArm, LeftHand, LeftUpLeg, LeftLeg, LeftFoot,
  LeftToeBase, ...). A name sits where the tool expects that joint: ``LeftArm`` at the
  shoulder (glenohumeral) joint, ``LeftShoulder`` (the clavicle) at the base of the neck,
  ``Neck`` at shoulder_center, ``Spine2`` (the chest, parent of neck and clavicles) at
  shoulder_center too. The hip helpers, which those rigs do not have, are ``LeftHipJoint`` /
  ``RightHipJoint`` (ignored by name-based mappers; they carry no offset).
* ``mixamo``: the same names with Mixamo's ``mixamorig:`` prefix.
* ``cmu``: the CMU motion-capture BVH names (Hips, LHipJoint, LeftUpLeg, LeftLeg, LeftFoot,
  LeftToeBase, LowerBack, Spine, Spine1, Neck, Head, LeftShoulder, LeftArm, LeftForeArm,
  LeftHand, LeftFingerBase, ...), whose hierarchy has the same zero-offset branch joints.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from stc_service.export.options import NamingPreset
from stc_service.skeleton.joints import JOINT_NAMES, Joint

_HUMANIK_JOINTS: dict[Joint, str] = {
    Joint.HIP_CENTER: "Hips",
    Joint.SPINE: "Spine1",
    Joint.SHOULDER_CENTER: "Spine2",
    Joint.HEAD: "Head",
    Joint.SHOULDER_LEFT: "LeftArm",
    Joint.ELBOW_LEFT: "LeftForeArm",
    Joint.WRIST_LEFT: "LeftHand",
    Joint.HAND_LEFT: "LeftHandMiddle1",
    Joint.SHOULDER_RIGHT: "RightArm",
    Joint.ELBOW_RIGHT: "RightForeArm",
    Joint.WRIST_RIGHT: "RightHand",
    Joint.HAND_RIGHT: "RightHandMiddle1",
    Joint.HIP_LEFT: "LeftUpLeg",
    Joint.KNEE_LEFT: "LeftLeg",
    Joint.ANKLE_LEFT: "LeftFoot",
    Joint.FOOT_LEFT: "LeftToeBase",
    Joint.HIP_RIGHT: "RightUpLeg",
    Joint.KNEE_RIGHT: "RightLeg",
    Joint.ANKLE_RIGHT: "RightFoot",
    Joint.FOOT_RIGHT: "RightToeBase",
}
_HUMANIK_BRANCHES: dict[Joint, str] = {
    Joint.SPINE: "Spine",
    Joint.HIP_LEFT: "LeftHipJoint",
    Joint.HIP_RIGHT: "RightHipJoint",
    Joint.HEAD: "Neck",
    Joint.SHOULDER_LEFT: "LeftShoulder",
    Joint.SHOULDER_RIGHT: "RightShoulder",
}
_CMU_JOINTS: dict[Joint, str] = {
    **_HUMANIK_JOINTS,
    Joint.SPINE: "Spine",
    Joint.SHOULDER_CENTER: "Spine1",
    Joint.HAND_LEFT: "LeftFingerBase",
    Joint.HAND_RIGHT: "RightFingerBase",
}
_CMU_BRANCHES: dict[Joint, str] = {
    **_HUMANIK_BRANCHES,
    Joint.SPINE: "LowerBack",
    Joint.HIP_LEFT: "LHipJoint",
    Joint.HIP_RIGHT: "RHipJoint",
}


@dataclass(frozen=True)
class BoneNames:
    """joints : the 20 names in joint-table order; branches : {child joint: helper name}."""

    preset: NamingPreset
    joints: tuple[str, ...]
    branches: Mapping[int, str]

    def branch(self, child: int) -> str:
        return self.branches[child]


def _preset(
    preset: NamingPreset, joints: dict[Joint, str], branches: dict[Joint, str], prefix: str = ""
) -> BoneNames:
    return BoneNames(
        preset,
        tuple(prefix + joints[j] for j in Joint),
        MappingProxyType({int(j): prefix + name for j, name in branches.items()}),
    )


PRESETS: Mapping[str, BoneNames] = MappingProxyType(
    {
        "stc": BoneNames(
            "stc",
            JOINT_NAMES,
            MappingProxyType({int(j): f"{JOINT_NAMES[j]}_branch" for j in _HUMANIK_BRANCHES}),
        ),
        "humanik": _preset("humanik", _HUMANIK_JOINTS, _HUMANIK_BRANCHES),
        "mixamo": _preset("mixamo", _HUMANIK_JOINTS, _HUMANIK_BRANCHES, "mixamorig:"),
        "cmu": _preset("cmu", _CMU_JOINTS, _CMU_BRANCHES),
    }
)


def bone_names(preset: NamingPreset) -> BoneNames:
    """The names of a preset (KeyError-free: presets are a closed Literal)."""
    return PRESETS[preset]
