"""Biovision hierarchy (BVH): a rest skeleton and per-frame joint rotations.

Conventions of the file written here:

* **Axes.** Y up, the subject facing +Z at the start, its left along +X (the usual BVH and
  CMU-mocap convention): world (x, y, z) -> BVH (-x, z, y). Right-handed, like the world.
* **Units.** Centimetres by default (``units="m"`` for metres).
* **Hierarchy.** The 20 joints, named by a preset (``naming.py``: the joint table's names by
  default, or HumanIK / Mixamo / CMU names), one fixed OFFSET per bone (the median length over
  the take, see ``joint_rotations``), rest pose a T-pose or an A-pose. The children of
  hip_center and shoulder_center hang from zero-offset helper joints (``<child>_branch``, like
  CMU's ``LHipJoint``): one rotation cannot aim three bones. Leaf joints end in an ``End Site``
  half as long as their own bone (cosmetic).
* **Channels.** ROOT hip_center: ``Xposition Yposition Zposition Zrotation Xrotation
  Yrotation`` with OFFSET 0 and the absolute position; every other joint: ``Zrotation Xrotation
  Yrotation``, degrees, meaning the local rotation Rz @ Rx @ Ry (parent frame <- joint frame).
* **Frames.** One per sequence frame; Frame Time = 1 / fps, so the frames must be consecutive.
  With ``rest_frame`` one more frame comes first: the rest pose (every rotation 0) at the
  first frame's root position.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from stc_service.export.checks import check_complete, check_consecutive, check_exportable
from stc_service.export.joint_rotations import BRANCHING, CHILDREN, solve_joint_rotations
from stc_service.export.naming import BoneNames, bone_names
from stc_service.export.options import NamingPreset, RestPose
from stc_service.skeleton.joints import PARENTS
from stc_service.skeleton.sequence import SkeletonSequence

BvhUnits = Literal["cm", "m"]
UNIT_SCALE: dict[str, float] = {"cm": 100.0, "m": 1.0}

WORLD_TO_BVH = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
"""(3, 3) rotation: world (x, y, z), +z up -> BVH axes, +Y up, subject facing +Z."""

ROTATION_CHANNELS = ("Zrotation", "Xrotation", "Yrotation")
END_SITE_FRACTION = 0.5


def euler_zxy_degrees(rotations: np.ndarray) -> np.ndarray:
    """angles : (..., 3) float degrees (z, x, y) with rotations = Rz(z) @ Rx(x) @ Ry(y).

    rotations : (..., 3, 3) float. Near x = +-90 deg only z + y or z - y is defined; the split
    chosen there still reproduces the matrix.
    """
    r = rotations
    x = np.arctan2(r[..., 2, 1], np.hypot(r[..., 0, 1], r[..., 1, 1]))
    z = np.arctan2(-r[..., 0, 1], r[..., 1, 1])
    y = np.arctan2(-r[..., 2, 0], r[..., 2, 2])
    locked = np.hypot(r[..., 0, 1], r[..., 1, 1]) < 1e-9
    if np.any(locked):
        # cos x = 0: put the whole turn into z (y = 0), read from the first column
        z = np.where(locked, np.arctan2(r[..., 1, 0], r[..., 0, 0]), z)
        y = np.where(locked, 0.0, y)
    return np.degrees(np.stack([z, x, y], axis=-1))


def _bvh_order() -> list[tuple[str, int, int]]:
    """(kind, joint, depth) in file order; kind is 'joint', 'branch' (helper) or 'end'."""
    order: list[tuple[str, int, int]] = []

    def visit(joint: int, depth: int) -> None:
        order.append(("joint", joint, depth))
        for child in CHILDREN[joint]:
            if joint in BRANCHING:
                order.append(("branch", child, depth + 1))
                visit(child, depth + 2)
            else:
                visit(child, depth + 1)
        if not CHILDREN[joint]:
            order.append(("end", joint, depth + 1))

    visit(0, 0)
    return order


def bvh_joint_names(naming: NamingPreset = "stc") -> list[str]:
    """The BVH joints in file (and channel) order: the 20 joints and the 6 branch helpers."""
    names = bone_names(naming)
    return [_name(names, kind, j) for kind, j, _ in _bvh_order() if kind != "end"]


def _name(names: BoneNames, kind: str, joint: int) -> str:
    return names.joints[joint] if kind == "joint" else names.branch(joint)


def _numbers(values: np.ndarray) -> str:
    """values : (n,) float -> '%.6f' text, without '-0.000000'."""
    values = np.where(np.abs(values) < 5e-7, 0.0, values)
    return " ".join(f"{v:.6f}" for v in values)


def bvh_bytes(
    sequence: SkeletonSequence,
    units: BvhUnits = "cm",
    naming: NamingPreset = "stc",
    rest_pose: RestPose = "t",
    rest_frame: bool = False,
) -> bytes:
    """The sequence as a BVH file (UTF-8 text); see the module docstring for the conventions.

    Raises ExportError for an empty sequence, missing joints or gaps in the frame indices
    (``formats.export_files`` applies the gap policy first).
    """
    check_exportable(sequence, "BVH")
    check_complete(sequence, "BVH")
    check_consecutive(sequence, "BVH")
    scale = UNIT_SCALE[units]
    names = bone_names(naming)
    posed = solve_joint_rotations(sequence.joints, sequence.frame_indices, rest_pose)
    offsets = posed.rest.offsets @ WORLD_TO_BVH.T * scale

    def to_bvh(r: np.ndarray) -> np.ndarray:
        return WORLD_TO_BVH @ r @ WORLD_TO_BVH.T

    lines = ["HIERARCHY"]
    columns = [posed.root_positions @ WORLD_TO_BVH.T * scale]
    closing: list[int] = []
    for kind, joint, depth in _bvh_order():
        while closing and closing[-1] >= depth:
            lines.append("\t" * closing.pop() + "}")
        pad = "\t" * depth
        parent_rotation = posed.rotations[:, PARENTS[joint]]
        if kind == "end":
            tip = offsets[joint] * END_SITE_FRACTION
            lines += [f"{pad}End Site", pad + "{", f"{pad}\tOFFSET {_numbers(tip)}", pad + "}"]
            continue
        name = _name(names, kind, joint)
        if kind == "branch":
            offset = np.zeros(3)
            local = np.swapaxes(parent_rotation, 1, 2) @ posed.branch_rotations[:, joint]
        else:
            offset = offsets[joint]
            incoming = posed.branch_rotations[:, joint]
            local = np.swapaxes(incoming, 1, 2) @ posed.rotations[:, joint]
        channels = " ".join(ROTATION_CHANNELS)
        if joint == 0 and kind == "joint":
            lines += [f"ROOT {name}", "{", "\tOFFSET 0.000000 0.000000 0.000000"]
            lines.append(f"\tCHANNELS 6 Xposition Yposition Zposition {channels}")
        else:
            lines += [f"{pad}JOINT {name}", pad + "{", f"{pad}\tOFFSET {_numbers(offset)}"]
            lines.append(f"{pad}\tCHANNELS 3 {channels}")
        closing.append(depth)
        columns.append(euler_zxy_degrees(to_bvh(local)))
    while closing:
        lines.append("\t" * closing.pop() + "}")

    motion = np.concatenate(columns, axis=1)
    if rest_frame:
        rest = np.zeros_like(motion[:1])
        rest[0, :3] = motion[0, :3]
        motion = np.concatenate([rest, motion])
    lines += ["MOTION", f"Frames: {len(motion)}", f"Frame Time: {1.0 / sequence.fps:.9f}"]
    lines += [_numbers(row) for row in motion]
    return ("\n".join(lines) + "\n").encode("utf-8")
