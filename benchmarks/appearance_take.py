"""The image-route skeleton of a short take, against the skeleton of the same take's true
meshes: the acceptance measure of issue 12 (``bench_appearance.py --take N``).

A take is ``N`` frames of one sweep case at ``fps``. Each frame is reconstructed from its
images (the attempts of ``reconstruction_attempts``, as ``reconstruct_frame``'s callers do);
both the reconstructed meshes and the simulator's true meshes then go through the product's
sequence pipeline: the initial skeleton per frame (``PipelineParams.skeleton_for``: the hull
settings for our meshes, the surface settings for the true ones, as ``stc process`` and
``stc skeleton`` choose them), the left/right alignment and the temporal adjustment, with
``PipelineParams``' defaults. A frame that fails (reconstruction or skeleton) stays in the
sequence with no joints and confidence 0, as ``jobs.tasks.sequence_task`` keeps it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from stc_service.jobs import stages
from stc_service.jobs.params import PipelineParams
from stc_service.reconstruction.metrics import surface_distance
from stc_service.skeleton.body_fit import body_frame
from stc_service.skeleton.initial import InitialParams
from stc_service.skeleton.joints import JOINT_NAMES, N_JOINTS
from stc_service.skeleton.mesh import MeshRejected

PIPELINE = PipelineParams()


@dataclass(frozen=True)
class TakeScore:
    """One method on one take.

    reconstructed : frames with a mesh, of ``n_frames``
    distances : (reconstructed,) float, surface distance to the true mesh, m
    images, true_meshes, truth : (T, 20, 3) float, the final skeletons from the
        reconstructed meshes and from the true meshes, and the simulator's joints
    """

    n_frames: int
    reconstructed: int
    distances: np.ndarray
    images: np.ndarray
    true_meshes: np.ndarray
    truth: np.ndarray

    @property
    def per_joint(self) -> np.ndarray:
        """(20,) float: mean distance, m, of the image-route joint to the true-mesh joint."""
        return np.linalg.norm(self.images - self.true_meshes, axis=2).mean(axis=0)

    @property
    def mpjpe(self) -> float:
        """Image-route skeleton against the true meshes' skeleton, m."""
        return float(self.per_joint.mean())

    @property
    def gap(self) -> float:
        """MPJPE against the simulator's joints, images minus true meshes, m."""
        images = np.linalg.norm(self.images - self.truth, axis=2).mean()
        meshes = np.linalg.norm(self.true_meshes - self.truth, axis=2).mean()
        return float(images - meshes)

    @property
    def bias(self) -> np.ndarray:
        """(20, 3) float: mean of image-route minus true-mesh joint, m, in each frame's true
        body frame (x right hip -> left hip, y forward, z up)."""
        local = [
            (self.images[k] - self.true_meshes[k]) @ frame
            for k, frame in enumerate(body_frame(t) for t in self.truth)
            if frame is not None
        ]
        return np.mean(local, axis=0)


def sequence_skeleton(
    meshes: Sequence[tuple[np.ndarray, np.ndarray] | None],
    facing: np.ndarray,
    source: str,
    params: InitialParams | None = None,
) -> np.ndarray:
    """The final skeleton (T, 20, 3) of a mesh sequence: ``meshes`` as (vertices (V, 3),
    faces (F, 3)) per frame, None for a failed frame; ``source`` "hull" (reconstructed) or
    "surface" (true meshes), whose settings the product chooses unless ``params`` is given.
    Raises ``ValueError`` when no frame gives a skeleton."""
    params = params or PIPELINE.skeleton_for("hull" if source == "hull" else "surface")
    joints = np.full((len(meshes), N_JOINTS, 3), np.nan)
    confidence = np.zeros((len(meshes), N_JOINTS))
    for k, mesh in enumerate(meshes):
        if mesh is None:
            continue
        try:
            skeleton = stages.extract_skeleton(mesh[0], mesh[1], facing, params)
        except MeshRejected:
            continue
        joints[k] = skeleton.joints
        confidence[k] = np.nan_to_num(skeleton.confidence)
    if not np.isfinite(joints).all(axis=-1).any():
        raise ValueError(f"no frame of the {source} meshes produced a skeleton")
    aligned, aligned_conf = stages.align(joints, confidence, PIPELINE.align)
    final, _ = stages.adjust(aligned, aligned_conf, PIPELINE.temporal)
    return np.asarray(final)


def true_mesh_skeleton(frames: Sequence[TrueFrame], facing: np.ndarray) -> np.ndarray:
    """The final skeleton (T, 20, 3) of the take's true meshes."""
    return sequence_skeleton([(f.vertices, f.faces) for f in frames], facing, "surface")


class TrueFrame(Protocol):
    """A frame's truth: its true mesh (vertices (V, 3), faces (F, 3)), joints (20, 3)."""

    vertices: np.ndarray
    faces: np.ndarray
    joints: np.ndarray


class Mesh(Protocol):
    """A reconstructed mesh: vertices (V, 3), faces (F, 3)."""

    vertices: np.ndarray
    faces: np.ndarray


def score_take(
    frames: Sequence[TrueFrame],
    results: Sequence[Mesh | None],
    true_meshes: np.ndarray,
    facing: np.ndarray,
    hull_params: InitialParams | None = None,
) -> TakeScore | None:
    """Score a take's reconstructions (None = the frame failed) against the skeleton of its
    true meshes, ``true_meshes`` (T, 20, 3); None when no reconstructed frame gave a
    skeleton (the take failed).  ``hull_params``: the reconstructions' skeleton settings,
    None for the product's."""
    distances = [
        surface_distance(
            r.vertices, r.faces, f.vertices, f.faces, rng=np.random.default_rng(0)
        ).symmetric
        for f, r in zip(frames, results, strict=True)
        if r is not None
    ]
    try:
        images = sequence_skeleton(
            [None if r is None else (r.vertices, r.faces) for r in results],
            facing,
            "hull",
            hull_params,
        )
    except ValueError:
        return None
    return TakeScore(
        n_frames=len(frames),
        reconstructed=len(distances),
        distances=np.array(distances),
        images=images,
        true_meshes=true_meshes,
        truth=np.stack([f.joints for f in frames]),
    )


def print_joint_table(taken: Sequence[TakeScore]) -> None:
    """Per joint over the takes: MPJPE against the true meshes' skeleton and the mean bias
    vector in the body frame (cm)."""
    per_joint = np.mean([s.per_joint for s in taken], axis=0)
    bias = np.mean([s.bias for s in taken], axis=0)
    print(f"  {'joint':<16} {'MPJPE cm':>9}   mean bias over the takes (x y z cm, body frame)")
    for j, joint in enumerate(JOINT_NAMES):
        print(
            f"  {joint:<16} {100 * per_joint[j]:9.2f}   "
            f"({100 * bias[j, 0]:+5.1f} {100 * bias[j, 1]:+5.1f} {100 * bias[j, 2]:+5.1f})"
        )
