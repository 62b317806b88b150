"""glTF 2.0 binary (.glb): a 20-joint skin with one animation of the take.

Conventions:

* **Axes and units.** glTF's own: metres, +Y up, the subject facing +Z at the start (its left
  along +X): world (x, y, z) -> glTF (-x, z, y).
* **Nodes.** Node j is joint j of the joint table (same order; names from a preset of
  ``naming.py``, the table's own by default), children as in the table; node 0 (hip_center)
  is the scene root and the skin's skeleton root. The nodes' own translations are the rest
  T-pose or A-pose (one fixed length per bone, the median over the take, see
  ``joint_rotations``) standing on the floor; inverse bind matrices undo that rest pose. The
  skin drives no mesh: importers build an armature from it.
* **Animation** ``"take"``: LINEAR samplers, times = frame index / fps (the skeleton JSON's
  ``t``). Channels: rotation of every node; translation of hip_center (its world position) and
  of the six children of hip_center and shoulder_center (spine, hips, head, shoulders), whose
  directions one rotation cannot carry. Those six translations are the measured per-frame
  vectors, so the pelvis and shoulder girdle keep their true shape (clavicles move); every other
  bone keeps its rest length. The keyframes therefore reproduce the input joints wherever the
  limb bones keep their length, unlike BVH, whose branches have fixed lengths too.

* **Confidence.** ``extras.stc`` names two accessors (SCALAR, T x 20, frame-major, joint-table
  order): ``confidence`` (0..1) and ``filled`` (1 where the export's gap policy filled the
  sample, 0 where it was measured).

The buffer is written by hand (JSON chunk + BIN chunk, little-endian float32), no glTF library.
"""

from __future__ import annotations

import json
import struct
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from stc_service.export.checks import check_complete, check_exportable
from stc_service.export.joint_rotations import BRANCHING, CHILDREN, solve_joint_rotations
from stc_service.export.naming import bone_names
from stc_service.export.options import NamingPreset, RestPose
from stc_service.skeleton.joints import N_JOINTS, PARENTS
from stc_service.skeleton.sequence import SkeletonSequence

WORLD_TO_GLTF = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
"""(3, 3) rotation: world (x, y, z), +z up -> glTF axes, +Y up, subject facing +Z."""

ANIMATED_TRANSLATIONS: tuple[int, ...] = (0,) + tuple(c for j in BRANCHING for c in CHILDREN[j])
"""Nodes with a translation channel: the root and the children of the branching joints."""

_FLOAT = 5126
_GLB_MAGIC, _JSON_CHUNK, _BIN_CHUNK = b"glTF", 0x4E4F534A, 0x004E4942


class _Buffer:
    """Float32 arrays packed into one binary buffer, one bufferView and accessor each."""

    def __init__(self) -> None:
        self.data = bytearray()
        self.views: list[dict[str, Any]] = []
        self.accessors: list[dict[str, Any]] = []

    def add(self, values: np.ndarray, kind: str, bounds: bool = False) -> int:
        """values : (count, ...) float -> accessor index; kind is SCALAR, VEC3, VEC4 or MAT4."""
        raw = np.ascontiguousarray(values, dtype="<f4")
        self.views.append({"buffer": 0, "byteOffset": len(self.data), "byteLength": raw.nbytes})
        self.data += raw.tobytes()
        accessor: dict[str, Any] = {
            "bufferView": len(self.views) - 1,
            "componentType": _FLOAT,
            "count": int(raw.shape[0]),
            "type": kind,
        }
        if bounds:
            flat = raw.reshape(raw.shape[0], -1)
            accessor["min"] = [float(v) for v in flat.min(axis=0)]
            accessor["max"] = [float(v) for v in flat.max(axis=0)]
        self.accessors.append(accessor)
        return len(self.accessors) - 1


def _continuous_quaternions(rotations: np.ndarray) -> np.ndarray:
    """quaternions : (T, 4) float (x, y, z, w) of rotations : (T, 3, 3), sign kept continuous."""
    q = Rotation.from_matrix(rotations).as_quat()
    if len(q) > 1:
        flips = np.cumprod(np.where(np.einsum("ti,ti->t", q[1:], q[:-1]) < 0, -1.0, 1.0))
        q[1:] *= flips[:, None]
    return q


def _glb(document: dict[str, Any], binary: bytes) -> bytes:
    text = json.dumps(document, separators=(",", ":")).encode("utf-8")
    text += b" " * (-len(text) % 4)
    binary += b"\x00" * (-len(binary) % 4)
    total = 12 + 8 + len(text) + 8 + len(binary)
    return b"".join(
        [
            struct.pack("<4sII", _GLB_MAGIC, 2, total),
            struct.pack("<II", len(text), _JSON_CHUNK),
            text,
            struct.pack("<II", len(binary), _BIN_CHUNK),
            binary,
        ]
    )


def glb_bytes(
    sequence: SkeletonSequence,
    naming: NamingPreset = "stc",
    rest_pose: RestPose = "t",
    filled: np.ndarray | None = None,
) -> bytes:
    """The sequence as a binary glTF 2.0 file; see the module docstring for the conventions.

    filled : (T, 20) bool, samples the gap policy filled (None: none). Raises ExportError for
    an empty sequence or missing joints.
    """
    check_exportable(sequence, "glTF")
    check_complete(sequence, "glTF")
    names = bone_names(naming).joints
    posed = solve_joint_rotations(sequence.joints, sequence.frame_indices, rest_pose)
    to_gltf = WORLD_TO_GLTF
    rest_positions = posed.rest.positions() @ to_gltf.T
    rest_offsets = posed.rest.offsets @ to_gltf.T
    buffer = _Buffer()

    nodes: list[dict[str, Any]] = []
    for j in range(N_JOINTS):
        node: dict[str, Any] = {
            "name": names[j],
            "translation": [float(v) for v in (rest_positions[0] if j == 0 else rest_offsets[j])],
        }
        if CHILDREN[j]:
            node["children"] = list(CHILDREN[j])
        nodes.append(node)

    inverse_bind = np.tile(np.eye(4), (N_JOINTS, 1, 1))
    inverse_bind[:, :3, 3] = -rest_positions
    bind_accessor = buffer.add(np.transpose(inverse_bind, (0, 2, 1)).reshape(N_JOINTS, 16), "MAT4")

    times = sequence.frame_indices.astype(np.float64) / sequence.fps
    time_accessor = buffer.add(times, "SCALAR", bounds=True)
    samplers: list[dict[str, Any]] = []
    channels: list[dict[str, Any]] = []

    def animate(node_index: int, path: str, values: np.ndarray, kind: str) -> None:
        output = buffer.add(values, kind)
        samplers.append({"input": time_accessor, "output": output, "interpolation": "LINEAR"})
        channels.append(
            {"sampler": len(samplers) - 1, "target": {"node": node_index, "path": path}}
        )

    for j in range(N_JOINTS):
        parent_frame = posed.rotations[:, PARENTS[j]] if j > 0 else np.eye(3)
        parent_inverse = np.swapaxes(parent_frame, -1, -2)
        local = to_gltf @ (parent_inverse @ posed.rotations[:, j]) @ to_gltf.T
        animate(j, "rotation", _continuous_quaternions(local), "VEC4")
        if j == 0:
            animate(j, "translation", posed.root_positions @ to_gltf.T, "VEC3")
        elif j in ANIMATED_TRANSLATIONS:
            bone = sequence.joints[:, j] - sequence.joints[:, PARENTS[j]]
            local_offset = np.einsum("tji,tj->ti", parent_frame, bone)
            animate(j, "translation", local_offset @ to_gltf.T, "VEC3")

    if filled is None:
        filled = np.zeros((sequence.n_frames, N_JOINTS), dtype=bool)
    confidence_accessor = buffer.add(sequence.confidence.reshape(-1), "SCALAR")
    filled_accessor = buffer.add(filled.astype(np.float32).reshape(-1), "SCALAR")
    document: dict[str, Any] = {
        "asset": {"version": "2.0", "generator": "stc-capture skeleton export"},
        "scene": 0,
        "scenes": [{"name": "stc", "nodes": [0]}],
        "nodes": nodes,
        "skins": [
            {
                "name": "stc_skeleton",
                "joints": list(range(N_JOINTS)),
                "skeleton": 0,
                "inverseBindMatrices": bind_accessor,
            }
        ],
        "animations": [{"name": "take", "samplers": samplers, "channels": channels}],
        "accessors": buffer.accessors,
        "bufferViews": buffer.views,
        "buffers": [{"byteLength": len(buffer.data)}],
        "extras": {
            "fps": sequence.fps,
            "stage": sequence.stage,
            "source_up": "+z",
            "stc": {"confidence": confidence_accessor, "filled": filled_accessor},
        },
    }
    return _glb(document, bytes(buffer.data))
