"""The simulated person: the MakeHuman body, its shape, and linear blend skinning.

The packaged asset (``assets/makehuman_body.npz``, built by ``scripts/build_body_asset.py``)
holds the MakeHuman skin mesh in world metres (+z up, facing +y, feet on z = 0), its 163-bone
rig, 8 skin weights per vertex, the MakeHuman shape targets and a material label per vertex.

Pose convention (:class:`Pose`): every bone has a rest frame parallel to the world axes, with
its origin at the bone's rest head. ``rotations[b]`` is bone b's rotation relative to its
parent, about its own head, expressed in those axes; identity everywhere is the rest pose.
Forward kinematics, parents before children::

    G[root] = R[root]            p[root] = rest_head[root] + root_translation
    G[b] = G[parent] @ R[b]      p[b] = p[parent] + G[parent] @ (rest_head[b] - rest_head[parent])

and a rest-pose point x bound to bone b moves to ``G[b] @ (x - rest_head[b]) + p[b]``; a
vertex blends these by its skin weights. Left and right are the subject's own: in the rest
pose the subject faces +y, so its left side (bones ``*.L``) is at -x.
"""

from __future__ import annotations

import functools
import importlib.resources
import math
import os
import types
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import IO

import numpy as np
import scipy.sparse

from drivers.sim.texture import Material

ASSET_NAME = "makehuman_body.npz"

GT_JOINT_NAMES: tuple[str, ...] = (
    "hip_center", "spine", "shoulder_center", "head",
    "shoulder_left", "elbow_left", "wrist_left", "hand_left",
    "shoulder_right", "elbow_right", "wrist_right", "hand_right",
    "hip_left", "knee_left", "ankle_left", "foot_left",
    "hip_right", "knee_right", "ankle_right", "foot_right",
)  # fmt: skip
"""The 20 ground-truth joints, in the order of ``stc_service.skeleton.joints.JOINT_NAMES``
(kept here because drivers never import stc_service; a test checks they agree)."""


def _side_definitions(side: str, letter: str) -> dict[str, tuple[tuple[str, str], ...]]:
    return {
        f"shoulder_{side}": ((f"upperarm01.{letter}", "head"),),
        f"elbow_{side}": ((f"lowerarm01.{letter}", "head"),),
        f"wrist_{side}": ((f"wrist.{letter}", "head"),),
        f"hand_{side}": tuple((f"finger{i}-1.{letter}", "head") for i in range(2, 6)),
        f"hip_{side}": ((f"upperleg01.{letter}", "head"),),
        f"knee_{side}": ((f"lowerleg01.{letter}", "head"),),
        f"ankle_{side}": ((f"foot.{letter}", "head"),),
        f"foot_{side}": tuple((f"toe{i}-1.{letter}", "head") for i in range(1, 6)),
    }


GT_JOINT_DEFINITIONS: Mapping[str, tuple[tuple[str, str], ...]] = types.MappingProxyType(
    {
        "hip_center": (("spine05", "head"),),
        "spine": (("spine03", "head"),),
        "shoulder_center": (("neck01", "head"),),
        "head": (("head", "head"), ("head", "tail")),
        **_side_definitions("left", "L"),
        **_side_definitions("right", "R"),
    }
)
"""Each ground-truth joint as the mean of bone heads / tails of the MakeHuman rig: the
definition of the ground truth itself (``bench_skeleton`` and the tests score against it)."""


class BodyAssetError(RuntimeError):
    """The packaged body asset is missing or malformed; rebuild it with
    ``python scripts/build_body_asset.py``."""


@dataclass(frozen=True, eq=False)
class BodyAsset:
    """The MakeHuman body in world metres, rest pose.

    vertices : (V, 3) float32, faces : (F, 3) int32 (outward, counter-clockwise)
    bone_parents : (B,) int, -1 for the root; parents come before their children
    bone_heads, bone_tails : (B, 3) float
    weight_bones : (V, K) int, weights : (V, K) float, rows sum to 1
    target_deltas : (V, 3) float, the caucasian-male-young target at weight 1
    target_head_deltas, target_tail_deltas : (B, 3) float, the same target on the joints
    material : (V,) uint8, 0 skin, 1 shirt, 2 trousers, 3 shoes, 4 hair
    shape_target_names : (S,) the MakeHuman shape targets (``caucasian-male-young`` among them)
    shape_target_deltas : (S, V, 3) float, each target at weight 1 on the vertices
    shape_target_head_deltas, shape_target_tail_deltas : (S, B, 3) float, on the joints
    """

    vertices: np.ndarray
    faces: np.ndarray
    bone_names: tuple[str, ...]
    bone_parents: np.ndarray
    bone_heads: np.ndarray
    bone_tails: np.ndarray
    weight_bones: np.ndarray
    weights: np.ndarray
    target_deltas: np.ndarray
    target_head_deltas: np.ndarray
    target_tail_deltas: np.ndarray
    material: np.ndarray
    shape_target_names: tuple[str, ...]
    shape_target_deltas: np.ndarray
    shape_target_head_deltas: np.ndarray
    shape_target_tail_deltas: np.ndarray
    _index: Mapping[str, int] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "_index", types.MappingProxyType({n: i for i, n in enumerate(self.bone_names)})
        )

    @property
    def n_bones(self) -> int:
        return len(self.bone_names)

    def bone_index(self, name: str) -> int:
        """Index of a bone by its MakeHuman name (``upperarm01.L``); KeyError if unknown."""
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(f"no bone {name!r} in the MakeHuman rig") from None

    def shape_target_index(self, name: str) -> int:
        """Index of a shape target by name; ValueError listing the known ones if unknown."""
        try:
            return self.shape_target_names.index(name)
        except ValueError:
            known = ", ".join(self.shape_target_names)
            raise ValueError(f"no shape target {name!r}; the asset has {known}") from None


def read_body_asset(source: str | os.PathLike[str] | IO[bytes]) -> BodyAsset:
    """Read an asset npz (a path or a binary file object) written by the build script."""
    try:
        with np.load(source, allow_pickle=False) as data:
            arrays = {name: data[name] for name in data.files}
    except (OSError, ValueError) as error:
        raise BodyAssetError(f"cannot read the body asset {source}: {error}") from error
    weights = arrays["weights"].astype(np.float64)
    # renormalise in double precision so that the identity pose reproduces the rest mesh
    weights /= weights.sum(axis=1, keepdims=True)
    return BodyAsset(
        vertices=arrays["vertices"],
        faces=arrays["faces"],
        bone_names=tuple(str(n) for n in arrays["bone_names"]),
        bone_parents=arrays["bone_parents"].astype(np.intp),
        bone_heads=arrays["bone_heads"],
        bone_tails=arrays["bone_tails"],
        weight_bones=arrays["weight_bones"].astype(np.intp),
        weights=weights,
        target_deltas=arrays["target_deltas"].astype(np.float64),
        target_head_deltas=arrays["target_head_deltas"],
        target_tail_deltas=arrays["target_tail_deltas"],
        material=arrays["material"],
        shape_target_names=tuple(str(n) for n in arrays["shape_target_names"]),
        shape_target_deltas=arrays["shape_target_deltas"].astype(np.float64)
        * float(arrays["shape_target_step_m"]),
        shape_target_head_deltas=arrays["shape_target_head_deltas"].astype(np.float64),
        shape_target_tail_deltas=arrays["shape_target_tail_deltas"].astype(np.float64),
    )


@functools.cache
def load_body_asset() -> BodyAsset:
    """The packaged MakeHuman body (read once, then cached)."""
    resource = importlib.resources.files("drivers.sim") / "assets" / ASSET_NAME
    if not resource.is_file():
        raise BodyAssetError(
            f"body asset {ASSET_NAME} is missing from drivers/sim/assets: run "
            "python scripts/build_body_asset.py --shared ../shared/data/makehuman"
        )
    with resource.open("rb") as stream:
        return read_body_asset(stream)


@dataclass(frozen=True)
class BodyShape:
    """How the base body is reshaped before posing.

    target_weight : weight of the caucasian-male-young target, in [0, 1]
    height_m : uniform rescale to this standing height (top of the head), None keeps it
    girth : scales the distance of the skin from the bones (1 keeps it), in [0.7, 1.4]
    targets : further MakeHuman shape targets as (name, weight in [0, 1]) pairs, added to the
        base body (``BodyAsset.shape_target_names`` lists them)
    """

    target_weight: float = 0.0
    height_m: float | None = None
    girth: float = 1.0
    targets: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        if not 0.0 <= self.target_weight <= 1.0:
            raise ValueError(f"target_weight must be in [0, 1], got {self.target_weight}")
        if self.height_m is not None and not 1.0 <= self.height_m <= 2.1:
            raise ValueError(f"height_m must be in [1.0, 2.1] m, got {self.height_m}")
        if not 0.7 <= self.girth <= 1.4:
            raise ValueError(f"girth must be in [0.7, 1.4], got {self.girth}")
        for name, weight in self.targets:
            if not 0.0 <= weight <= 1.0:
                raise ValueError(f"weight of target {name!r} must be in [0, 1], got {weight}")


BODY_SHAPES: Mapping[str, BodyShape] = types.MappingProxyType(
    {
        "default": BodyShape(),
        "tall-male": BodyShape(target_weight=1.0, height_m=1.85),
        "short-slim": BodyShape(target_weight=0.0, height_m=1.55, girth=0.88),
        "broad": BodyShape(target_weight=1.0, girth=1.12),
    }
)
"""Named body shapes, for tests and the sim backend's ``body_shape`` option."""


@dataclass(frozen=True, eq=False)
class Pose:
    """A pose of the rig (see the module docstring for the convention).

    root_translation : (3,) float, metres, added to the root bone's rest head
    rotations : (B, 3, 3) float, each bone's rotation relative to its parent, rest = identity
    """

    root_translation: np.ndarray
    rotations: np.ndarray

    def __post_init__(self) -> None:
        translation = np.asarray(self.root_translation, dtype=np.float64)
        rotations = np.asarray(self.rotations, dtype=np.float64)
        if translation.shape != (3,):
            raise ValueError(f"root_translation must be (3,), got {translation.shape}")
        if rotations.ndim != 3 or rotations.shape[1:] != (3, 3):
            raise ValueError(f"rotations must be (B, 3, 3), got {rotations.shape}")
        object.__setattr__(self, "root_translation", translation)
        object.__setattr__(self, "rotations", rotations)

    @classmethod
    def identity(cls, n_bones: int) -> Pose:
        """The rest pose."""
        return cls(np.zeros(3), np.broadcast_to(np.eye(3), (n_bones, 3, 3)).copy())


@dataclass(frozen=True, eq=False)
class PosedBody:
    """The body in one pose, world metres.

    vertices : (V, 3) float32, faces : (F, 3) int32
    joints : (20, 3) float, the ground-truth joints in the order of ``GT_JOINT_NAMES``
    bone_heads, bone_tails : (B, 3) float
    texcoords : (V, 3) float32, the rest-pose vertex positions (for solid textures)
    material : (V,) uint8, 0 skin, 1 shirt, 2 trousers, 3 shoes, 4 hair
    """

    vertices: np.ndarray
    faces: np.ndarray
    joints: np.ndarray
    bone_heads: np.ndarray
    bone_tails: np.ndarray
    texcoords: np.ndarray
    material: np.ndarray


def _bone_levels(parents: np.ndarray) -> list[np.ndarray]:
    """Bone indices grouped by depth in the tree: [roots, their children, ...]."""
    depth = np.zeros(len(parents), dtype=np.intp)
    for bone, parent in enumerate(parents):
        if parent >= bone:
            raise BodyAssetError("bones must be sorted parents first; rebuild the asset")
        depth[bone] = 0 if parent < 0 else depth[parent] + 1
    return [np.flatnonzero(depth == d) for d in range(int(depth.max()) + 1)]


def _perpendicular_offsets(points: np.ndarray, heads: np.ndarray, tails: np.ndarray) -> np.ndarray:
    """Offset of each point from the nearest point of its bone segment.

    points : (V, 3), heads, tails : (V, K, 3) -> (V, K, 3)
    """
    axis = tails - heads
    length_sq = np.maximum(np.einsum("vki,vki->vk", axis, axis), 1e-12)
    along = np.einsum("vki,vki->vk", points[:, None, :] - heads, axis) / length_sq
    nearest = heads + np.clip(along, 0.0, 1.0)[..., None] * axis
    return points[:, None, :] - nearest


class BodyModel:
    """A shaped body: rest geometry, forward kinematics and linear blend skinning.

    rest_vertices : (V, 3) float, rest_heads, rest_tails : (B, 3) float,
    rest_joints : (20, 3) float, all world metres
    """

    def __init__(self, asset: BodyAsset, shape: BodyShape | None = None) -> None:
        self.asset = asset
        self.shape = shape if shape is not None else BodyShape()
        vertices, heads, tails = self._shaped_rest(asset, self.shape)
        self.rest_vertices = vertices
        self.rest_heads = heads
        self.rest_tails = tails
        self.faces = asset.faces
        self.material = asset.material
        self.texcoords = vertices.astype(np.float32)
        self.parents = asset.bone_parents
        self._levels = _bone_levels(asset.bone_parents)
        n_vertices, per_vertex = asset.weight_bones.shape
        self._weights = scipy.sparse.csr_matrix(
            (
                asset.weights.ravel(),
                (np.repeat(np.arange(n_vertices), per_vertex), asset.weight_bones.ravel()),
            ),
            shape=(n_vertices, asset.n_bones),
        )
        self._joint_matrix = self._ground_truth_matrix(asset)
        self.rest_joints = self._joint_matrix @ np.concatenate([heads, tails])

    @staticmethod
    def _shaped_rest(
        asset: BodyAsset, shape: BodyShape
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        vertices = asset.vertices.astype(np.float64)
        heads = asset.bone_heads.copy()
        tails = asset.bone_tails.copy()
        if shape.target_weight != 0.0:
            vertices += shape.target_weight * asset.target_deltas
            heads += shape.target_weight * asset.target_head_deltas
            tails += shape.target_weight * asset.target_tail_deltas
        for name, weight in shape.targets:
            target = asset.shape_target_index(name)
            vertices += weight * asset.shape_target_deltas[target]
            heads += weight * asset.shape_target_head_deltas[target]
            tails += weight * asset.shape_target_tail_deltas[target]
        if shape.girth != 1.0:
            offsets = _perpendicular_offsets(
                vertices, heads[asset.weight_bones], tails[asset.weight_bones]
            )
            vertices += (shape.girth - 1.0) * np.einsum("vk,vki->vi", asset.weights, offsets)
        if shape.target_weight != 0.0 or shape.girth != 1.0 or shape.targets:
            low, high = vertices.min(axis=0), vertices.max(axis=0)
            shift = np.array([-(low[0] + high[0]) / 2, -(low[1] + high[1]) / 2, -low[2]])
            vertices += shift
            heads += shift
            tails += shift
        if shape.height_m is not None:
            scale = shape.height_m / float(vertices[:, 2].max())
            vertices *= scale
            heads *= scale
            tails *= scale
        return vertices, heads, tails

    @staticmethod
    def _ground_truth_matrix(asset: BodyAsset) -> np.ndarray:
        """(20, 2B) averaging matrix: joints = M @ concat(heads, tails)."""
        matrix = np.zeros((len(GT_JOINT_NAMES), 2 * asset.n_bones))
        for row, name in enumerate(GT_JOINT_NAMES):
            terms = GT_JOINT_DEFINITIONS[name]
            for bone, end in terms:
                column = asset.bone_index(bone) + (asset.n_bones if end == "tail" else 0)
                matrix[row, column] += 1.0 / len(terms)
        return matrix

    @property
    def n_bones(self) -> int:
        return self.asset.n_bones

    @property
    def height_m(self) -> float:
        """Standing height in the rest pose (top of the head above the floor)."""
        return float(self.rest_vertices[:, 2].max())

    def bone_index(self, name: str) -> int:
        return self.asset.bone_index(name)

    def identity_pose(self) -> Pose:
        return Pose.identity(self.n_bones)

    def forward_kinematics(
        self, rotations: np.ndarray, root_translation: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Global bone rotations and posed heads, batched over any leading axes.

        rotations : (..., B, 3, 3) float, local, root_translation : (..., 3) float
        returns global_rotations (..., B, 3, 3), heads (..., B, 3)
        """
        rotations = np.asarray(rotations, dtype=np.float64)
        batch = rotations.shape[:-3]
        global_rotations = np.empty_like(rotations)
        heads = np.empty((*batch, self.n_bones, 3))
        roots = self._levels[0]
        global_rotations[..., roots, :, :] = rotations[..., roots, :, :]
        heads[..., roots, :] = self.rest_heads[roots] + np.asarray(root_translation)[..., None, :]
        for level in self._levels[1:]:
            parents = self.parents[level]
            parent_rotations = global_rotations[..., parents, :, :]
            global_rotations[..., level, :, :] = parent_rotations @ rotations[..., level, :, :]
            offsets = self.rest_heads[level] - self.rest_heads[parents]
            heads[..., level, :] = heads[..., parents, :] + np.einsum(
                "...bij,bj->...bi", parent_rotations, offsets
            )
        return global_rotations, heads

    def tails_of(self, global_rotations: np.ndarray, heads: np.ndarray) -> np.ndarray:
        """Posed bone tails (..., B, 3) from forward kinematics' output."""
        return heads + np.einsum(
            "...bij,bj->...bi", global_rotations, self.rest_tails - self.rest_heads
        )

    def joints_of(self, global_rotations: np.ndarray, heads: np.ndarray) -> np.ndarray:
        """Ground-truth joints (..., 20, 3) from forward kinematics' output."""
        ends = np.concatenate([heads, self.tails_of(global_rotations, heads)], axis=-2)
        return np.einsum("jc,...ci->...ji", self._joint_matrix, ends)

    def skin_points(
        self,
        global_rotations: np.ndarray,
        heads: np.ndarray,
        vertex_indices: np.ndarray | None = None,
    ) -> np.ndarray:
        """Linear blend skinning of (a subset of) the vertices, batched.

        global_rotations : (..., B, 3, 3), heads : (..., B, 3) from :meth:`forward_kinematics`
        vertex_indices : (S,) int, None for all vertices
        returns (..., S, 3) float64
        """
        weights = self._weights if vertex_indices is None else self._weights[vertex_indices]
        rest = self.rest_vertices if vertex_indices is None else self.rest_vertices[vertex_indices]
        batch = heads.shape[:-2]
        translations = heads - np.einsum("...bij,bj->...bi", global_rotations, self.rest_heads)
        # per-bone 3x4 transforms, blended per vertex by one sparse product: (S, B) @ (B, 12 N)
        transforms = np.concatenate(
            [global_rotations.reshape(*batch, self.n_bones, 9), translations], axis=-1
        )
        columns = np.moveaxis(transforms, -2, 0).reshape(self.n_bones, -1)
        blended = np.moveaxis((weights @ columns).reshape(len(rest), *batch, 12), 0, -2)
        rotation = blended[..., :9].reshape(*batch, len(rest), 3, 3)
        return np.einsum("...vij,vj->...vi", rotation, rest) + blended[..., 9:]

    def pose(self, pose: Pose) -> PosedBody:
        """Pose the body by forward kinematics and linear blend skinning."""
        if pose.rotations.shape[0] != self.n_bones:
            raise ValueError(
                f"pose has {pose.rotations.shape[0]} bone rotations, the rig has {self.n_bones}"
            )
        global_rotations, heads = self.forward_kinematics(pose.rotations, pose.root_translation)
        return PosedBody(
            vertices=self.skin_points(global_rotations, heads).astype(np.float32),
            faces=self.faces,
            joints=self.joints_of(global_rotations, heads),
            bone_heads=heads,
            bone_tails=self.tails_of(global_rotations, heads),
            texcoords=self.texcoords,
            material=self.material,
        )

    def sole_vertex_indices(self, max_height_m: float = 0.012) -> np.ndarray:
        """Vertices of the soles (shoe material, within ``max_height_m`` of the floor at rest).

        returns (S,) int
        """
        low = self.rest_vertices[:, 2] < max_height_m
        return np.flatnonzero(low & (self.material == Material.SHOES))

    def leg_length_m(self) -> float:
        """Mean hip-to-knee plus knee-to-ankle length at rest."""
        joints = dict(zip(GT_JOINT_NAMES, self.rest_joints, strict=True))
        total = 0.0
        for side in ("left", "right"):
            total += math.dist(joints[f"hip_{side}"], joints[f"knee_{side}"])
            total += math.dist(joints[f"knee_{side}"], joints[f"ankle_{side}"])
        return total / 2
