"""Build the compact simulated-body asset from the raw MakeHuman files.

Usage::

    python scripts/build_body_asset.py [--shared ../shared/data/makehuman] \
        -o drivers/sim/assets/makehuman_body.npz

What it derives (see ``drivers/sim/assets/ATTRIBUTION.md``):

* the skin (face group ``body``) of ``base.obj``, converted from MakeHuman's Y-up decimetres
  facing +z to world metres, +z up, facing +y, feet on z = 0, centred at x = y = 0; quads split
  into triangles (the source winding is already consistent and outward);
* the skeleton of ``default.mhskel``: each joint is the mean of its listed vertices of the FULL
  base mesh (helper and joint-marker groups included, as MakeHuman does), then transformed;
  bones sorted so that every parent comes before its children;
* the skin weights of ``default_weights.mhw``, reduced to the 8 largest per vertex and
  renormalised;
* the ``caucasian-male-young`` shape target as per-vertex deltas, and as deltas of every bone
  head and tail (the mean of the target deltas of the joint's vertices, so that shaped joints
  are exact);
* every target in ``targets/`` (sorted by name) the same way, the vertex deltas packed as
  int16 in steps of ``SHAPE_DELTA_STEP_M`` (0.1 mm; the largest delta is 0.18 m) to
  keep the asset compact, the bone deltas exact (float32);
* a per-vertex material label (0 skin, 1 shirt, 2 trousers, 3 shoes, 4 hair) from the
  dominant skin-weight bone.

The output is deterministic: the same inputs give the same bytes (fixed zip timestamps).
"""

from __future__ import annotations

import argparse
import io
import json
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drivers.sim.texture import Material

DEFAULT_SHARED = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "makehuman"
DEFAULT_OUTPUT = (
    Path(__file__).resolve().parents[1] / "drivers" / "sim" / "assets" / "makehuman_body.npz"
)
TARGET_NAME = "caucasian-male-young"
SOURCE_COMMIT = "a8bc2d54"
BODY_GROUP = "body"
WEIGHTS_PER_VERTEX = 8
SHAPE_DELTA_STEP_M = 1e-4
"""Quantisation step of the packed shape-target vertex deltas (int16: up to +-3.3 m)."""

DECIMETRE = 0.1
MAKEHUMAN_TO_WORLD = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
"""MakeHuman (x, y up, z forward) -> world (x, y forward, z up), a proper rotation.

The subject's own left (+x in MakeHuman, facing +z) lands at world -x, facing +y.
"""

SKIN, SHIRT, TROUSERS, SHOES, HAIR = (int(m) for m in Material)
SHIRT_BONES = (
    "spine04",
    "spine03",
    "spine02",
    "spine01",
    "breast",
    "clavicle",
    "shoulder01",
    "upperarm01",
    "upperarm02",
)
TROUSER_BONES = (
    "root",
    "spine05",
    "pelvis",
    "upperleg01",
    "upperleg02",
    "lowerleg01",
    "lowerleg02",
)
SHOE_BONES = ("foot", "toe")
HAIR_BONES = ("head", "special03", "special06", "temporalis01", "temporalis02")
"""Bones that carry the scalp (the cranium, the temples and behind the ears)."""
HAIRLINE_FRONT_ABOVE_EYES_M = 0.045
"""Hairline height above the eye joints at the front of the head."""
HAIRLINE_BACK_BELOW_EYES_M = 0.05
"""Hairline height below the eye joints at the back of the head (the nape)."""
EAR_TOP_ABOVE_EYES_M = 0.034
EAR_MIN_HALF_WIDTH_M = 0.066
"""The ears (left bare): the scalp-bone vertices further than this from the midline, below the
ear top."""


@dataclass(frozen=True)
class RawMakeHuman:
    """The parsed source files, in MakeHuman coordinates (decimetres, Y-up, facing +z).

    vertices : (N, 3) float, the full base mesh
    body_quads : (Q, 4) int, faces of group ``body`` (0-based, full-mesh indices)
    """

    vertices: np.ndarray
    body_quads: np.ndarray
    skeleton: Mapping[str, object]
    weights: Mapping[str, list[list[float]]]
    target_indices: np.ndarray
    target_deltas: np.ndarray
    shape_targets: Mapping[str, tuple[np.ndarray, np.ndarray]]
    """Every target of ``targets/`` by name: vertex indices (K,) and deltas (K, 3)."""


def read_obj(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (N, 3) and the quads of face group ``body`` (Q, 4) of a MakeHuman OBJ."""
    vertices: list[list[float]] = []
    quads: list[list[int]] = []
    group = ""
    with path.open(encoding="utf-8") as lines:
        for line in lines:
            if line.startswith("v "):
                vertices.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("g "):
                group = line.split()[1]
            elif line.startswith("f ") and group == BODY_GROUP:
                face = [int(token.split("/")[0]) - 1 for token in line.split()[1:]]
                if len(face) != 4:
                    raise ValueError(f"{path}: expected quads in group body, got {len(face)}-gon")
                quads.append(face)
    return np.asarray(vertices, dtype=np.float64), np.asarray(quads, dtype=np.int64)


def read_target(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """A MakeHuman ``.target``: vertex indices (K,) and deltas (K, 3), decimetres."""
    indices: list[int] = []
    deltas: list[list[float]] = []
    with path.open(encoding="utf-8") as lines:
        for line in lines:
            fields = line.split()
            if not fields or fields[0].startswith("#"):
                continue
            indices.append(int(fields[0]))
            deltas.append([float(x) for x in fields[1:4]])
    return np.asarray(indices, dtype=np.int64), np.asarray(deltas, dtype=np.float64)


def read_makehuman(shared: Path) -> RawMakeHuman:
    vertices, quads = read_obj(shared / "base.obj")
    skeleton = json.loads((shared / "default.mhskel").read_text(encoding="utf-8"))
    weights = json.loads((shared / "default_weights.mhw").read_text(encoding="utf-8"))["weights"]
    target_indices, target_deltas = read_target(shared / "targets" / f"{TARGET_NAME}.target")
    shape_targets = {
        path.stem: read_target(path) for path in sorted((shared / "targets").glob("*.target"))
    }
    return RawMakeHuman(
        vertices, quads, skeleton, weights, target_indices, target_deltas, shape_targets
    )


def topological_bone_order(bones: Mapping[str, Mapping[str, object]]) -> list[str]:
    """Bone names, depth first from the root, children in file order (parents first)."""
    children: dict[str | None, list[str]] = {}
    for name, bone in bones.items():
        parent = bone["parent"]
        children.setdefault(parent if isinstance(parent, str) else None, []).append(name)
    order: list[str] = []
    stack = list(reversed(children.get(None, [])))
    while stack:
        name = stack.pop()
        order.append(name)
        stack.extend(reversed(children.get(name, [])))
    if len(order) != len(bones):
        raise ValueError("skeleton is not a tree rooted at bones without a parent")
    return order


def dominant_material(bone_name: str) -> int:
    stem = bone_name.split(".")[0]
    if stem.startswith(SHOE_BONES):
        return SHOES
    if stem in TROUSER_BONES or stem.startswith("pelvis"):
        return TROUSERS
    if stem in SHIRT_BONES or stem.startswith("breast"):
        return SHIRT
    return SKIN


def material_labels(
    vertices: np.ndarray,
    dominant_bone: np.ndarray,
    bone_names: list[str],
    eye_height: float,
    head_front_y: float,
    head_back_y: float,
) -> np.ndarray:
    """Per-vertex material (V,) uint8 from the dominant bone; hair above a sloping hairline.

    vertices : (V, 3) float, world metres (rest pose)
    dominant_bone : (V,) int, index into ``bone_names`` of each vertex's largest weight
    """
    labels = np.array([dominant_material(bone_names[b]) for b in dominant_bone], dtype=np.uint8)
    scalp_bone = np.array([bone_names[b].split(".")[0] in HAIR_BONES for b in dominant_bone])
    # the hairline rises linearly from the nape (back of the head) to the forehead
    along = np.clip((vertices[:, 1] - head_back_y) / (head_front_y - head_back_y), 0.0, 1.0)
    hairline = (
        eye_height
        - HAIRLINE_BACK_BELOW_EYES_M
        + along * (HAIRLINE_FRONT_ABOVE_EYES_M + HAIRLINE_BACK_BELOW_EYES_M)
    )
    ears = (np.abs(vertices[:, 0]) > EAR_MIN_HALF_WIDTH_M) & (
        vertices[:, 2] < eye_height + EAR_TOP_ABOVE_EYES_M
    )
    labels[scalp_bone & (vertices[:, 2] > hairline) & ~ears] = HAIR
    return labels


def build_arrays(raw: RawMakeHuman) -> dict[str, np.ndarray]:
    """Every array of the asset, keyed by its name in the npz."""
    body_vertex_ids = np.unique(raw.body_quads)
    remap = np.full(len(raw.vertices), -1, dtype=np.int64)
    remap[body_vertex_ids] = np.arange(len(body_vertex_ids))
    quads = remap[raw.body_quads]
    triangles = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])

    full_deltas = np.zeros_like(raw.vertices)
    full_deltas[raw.target_indices] = raw.target_deltas

    bones = raw.skeleton["bones"]
    joints = raw.skeleton["joints"]
    assert isinstance(bones, dict) and isinstance(joints, dict)
    order = topological_bone_order(bones)
    index = {name: i for i, name in enumerate(order)}
    parents = np.array(
        [index[bones[n]["parent"]] if bones[n]["parent"] else -1 for n in order], dtype=np.int32
    )

    def joint_mean(points: np.ndarray, joint: str) -> np.ndarray:
        return points[np.asarray(joints[joint], dtype=np.int64)].mean(axis=0)

    heads_mh = np.array([joint_mean(raw.vertices, bones[n]["head"]) for n in order])
    tails_mh = np.array([joint_mean(raw.vertices, bones[n]["tail"]) for n in order])
    head_deltas_mh = np.array([joint_mean(full_deltas, bones[n]["head"]) for n in order])
    tail_deltas_mh = np.array([joint_mean(full_deltas, bones[n]["tail"]) for n in order])

    rotate = MAKEHUMAN_TO_WORLD * DECIMETRE
    body_world = raw.vertices[body_vertex_ids] @ rotate.T
    low, high = body_world.min(axis=0), body_world.max(axis=0)
    offset = np.array([-(low[0] + high[0]) / 2, -(low[1] + high[1]) / 2, -low[2]])
    vertices = body_world + offset

    weight_matrix = np.zeros((len(raw.vertices), len(order)))
    for name, pairs in raw.weights.items():
        for vertex, weight in pairs:
            weight_matrix[int(vertex), index[name]] = weight
    weight_matrix = weight_matrix[body_vertex_ids]
    # stable sort: ties keep the lower bone index, so the output is deterministic
    top = np.argsort(-weight_matrix, axis=1, kind="stable")[:, :WEIGHTS_PER_VERTEX]
    top_weights = np.take_along_axis(weight_matrix, top, axis=1)
    if (top_weights.sum(axis=1) <= 0).any():
        raise ValueError("some body vertices have no skin weight")
    top_weights /= top_weights.sum(axis=1, keepdims=True)

    shape_vertex_deltas, shape_head_deltas, shape_tail_deltas = [], [], []
    for indices, deltas in raw.shape_targets.values():
        full = np.zeros_like(raw.vertices)
        full[indices] = deltas
        shape_vertex_deltas.append(full[body_vertex_ids] @ rotate.T)
        shape_head_deltas.append([joint_mean(full, bones[n]["head"]) for n in order])
        shape_tail_deltas.append([joint_mean(full, bones[n]["tail"]) for n in order])
    packed_shape_deltas = np.round(np.array(shape_vertex_deltas) / SHAPE_DELTA_STEP_M)
    if np.abs(packed_shape_deltas).max() > np.iinfo(np.int16).max:
        raise ValueError("a shape target moves a vertex beyond the int16 packing range")

    heads = heads_mh @ rotate.T + offset
    eye_height = float(heads[[index["eye.L"], index["eye.R"]], 2].mean())
    head_vertices = vertices[np.isin(top[:, 0], [index["head"]])]
    material = material_labels(
        vertices,
        top[:, 0],
        order,
        eye_height=eye_height,
        head_front_y=float(head_vertices[:, 1].max()),
        head_back_y=float(head_vertices[:, 1].min()),
    )
    return {
        "vertices": vertices.astype(np.float32),
        "faces": triangles.astype(np.int32),
        "bone_names": np.array(order),
        "bone_parents": parents,
        "bone_heads": heads,
        "bone_tails": tails_mh @ rotate.T + offset,
        "weight_bones": top.astype(np.uint8),
        "weights": top_weights.astype(np.float32),
        "target_deltas": (full_deltas[body_vertex_ids] @ rotate.T).astype(np.float32),
        "target_head_deltas": head_deltas_mh @ rotate.T,
        "target_tail_deltas": tail_deltas_mh @ rotate.T,
        "material": material,
        "shape_target_names": np.array(list(raw.shape_targets)),
        "shape_target_deltas": packed_shape_deltas.astype(np.int16),
        "shape_target_step_m": np.array(SHAPE_DELTA_STEP_M),
        "shape_target_head_deltas": (np.array(shape_head_deltas) @ rotate.T).astype(np.float32),
        "shape_target_tail_deltas": (np.array(shape_tail_deltas) @ rotate.T).astype(np.float32),
        "source": np.array(
            f"makehuman {SOURCE_COMMIT}; target {TARGET_NAME}; "
            f"shape targets {', '.join(raw.shape_targets)}"
        ),
    }


def write_npz(path: Path, arrays: Mapping[str, np.ndarray]) -> None:
    """An ``np.load``-able npz with fixed timestamps, so the bytes are reproducible."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, "w") as archive:
        for name, array in arrays.items():
            buffer = io.BytesIO()
            np.lib.format.write_array(buffer, np.asarray(array, order="C"), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            archive.writestr(info, buffer.getvalue(), compresslevel=9)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--shared",
        type=Path,
        default=DEFAULT_SHARED,
        help="folder with base.obj, default.mhskel, default_weights.mhw, targets/",
    )
    parser.add_argument("-o", "--output", type=Path, default=DEFAULT_OUTPUT)
    args = parser.parse_args(argv)
    if not (args.shared / "base.obj").is_file():
        parser.error(f"no base.obj in {args.shared}: pass --shared <path to data/makehuman>")
    arrays = build_arrays(read_makehuman(args.shared))
    write_npz(args.output, arrays)
    size_kb = args.output.stat().st_size / 1024
    print(
        f"wrote {args.output} ({size_kb:.0f} KiB): {len(arrays['vertices'])} vertices, "
        f"{len(arrays['faces'])} triangles, {len(arrays['bone_names'])} bones"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
