"""Truth-free checks of a skeleton sequence on real captured surfaces (no joint truth).

What a skeleton on a real person can be held to without knowing where the joints are:

* every joint in every frame (completeness);
* no left/right flips: from frame to frame each limb stays nearer its own previous position
  than its twin's (:func:`flip_frames`);
* each limb root (hip, shoulder) on the side of its own limb: nearer the root of its own
  thigh / upper arm (the patch's vertices where it meets the trunk) than the other one's, so
  the thigh and upper arm do not cross the midline to reach their knee and elbow
  (:func:`wrong_side_frames`);
* joints inside the surface (generalised winding number, :func:`inside_surface`);
* bone lengths steady over the take (coefficient of variation).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from stc_service.skeleton.joints import LEFT_ARM, LEFT_LEG, RIGHT_ARM, RIGHT_LEG, Joint
from stc_service.skeleton.segment import Part

ROOT_CONTACT_M = 0.04
"""a limb patch vertex within this of the trunk patch is part of the limb's root"""

LIMB_ROOTS = (
    (Joint.HIP_LEFT, Joint.HIP_RIGHT, Part.THIGH_L, Part.THIGH_R, Part.LOWER_TORSO),
    (
        Joint.SHOULDER_LEFT,
        Joint.SHOULDER_RIGHT,
        Part.UPPER_ARM_L,
        Part.UPPER_ARM_R,
        Part.UPPER_TORSO,
    ),
)


def read_scan(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """A scan npz (Y-up metres) -> vertices (T, V, 3) in the world (+z up, feet on z = 0) and
    faces (F, 3)."""
    with np.load(path) as data:
        v = data["vertices"].astype(np.float64)
        faces = data["faces"].astype(np.int64)
    world = np.stack([v[..., 0], -v[..., 2], v[..., 1]], axis=-1)
    world[..., 2] -= world[..., 2].min()
    return world, faces


def limb_root(vertices: np.ndarray, labels: np.ndarray, limb: Part, trunk: Part) -> np.ndarray:
    """(3,) centroid of the ``limb`` patch's vertices within ROOT_CONTACT_M of the ``trunk``
    patch (NaN when the patches do not touch). vertices : (V, 3), labels : (V,) Part or -1."""
    limb_points, trunk_points = vertices[labels == limb], vertices[labels == trunk]
    if len(limb_points) == 0 or len(trunk_points) == 0:
        return np.full(3, np.nan)
    distance, _ = cKDTree(trunk_points).query(limb_points)
    near = limb_points[distance < ROOT_CONTACT_M]
    return near.mean(axis=0) if len(near) else np.full(3, np.nan)


def wrong_side(joints: np.ndarray, vertices: np.ndarray, labels: np.ndarray) -> list[str]:
    """Limb roots of one frame that sit nearer the other limb's root than their own.

    joints : (20, 3) with the labels' sides (the per-frame skeleton), vertices : (V, 3),
    labels : (V,) -> names of the wrong joints (empty when all four are right)."""
    wrong = []
    for left, right, limb_l, limb_r, trunk in LIMB_ROOTS:
        root_l = limb_root(vertices, labels, limb_l, trunk)
        root_r = limb_root(vertices, labels, limb_r, trunk)
        if not (np.isfinite(root_l).all() and np.isfinite(root_r).all()):
            continue
        for joint, own, other in ((left, root_l, root_r), (right, root_r, root_l)):
            if np.linalg.norm(joints[joint] - own) >= np.linalg.norm(joints[joint] - other):
                wrong.append(Joint(joint).name.lower())
    return wrong


def flip_frames(joints: np.ndarray) -> np.ndarray:
    """(T - 1,) bool: between frames t and t + 1 an arm or leg pair is nearer its twin's
    previous position than its own. joints : (T, 20, 3)."""
    flips = np.zeros(len(joints) - 1, dtype=bool)
    for left, right in ((LEFT_ARM, RIGHT_ARM), (LEFT_LEG, RIGHT_LEG)):
        lj, rj = joints[:, list(left)], joints[:, list(right)]
        same = np.linalg.norm(lj[1:] - lj[:-1], axis=2).sum(1) + np.linalg.norm(
            rj[1:] - rj[:-1], axis=2
        ).sum(1)
        crossed = np.linalg.norm(lj[1:] - rj[:-1], axis=2).sum(1) + np.linalg.norm(
            rj[1:] - lj[:-1], axis=2
        ).sum(1)
        flips |= crossed < same
    return flips


def winding_numbers(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(P,) generalised winding number of each point (1 inside a closed outward surface, 0
    outside). points : (P, 3), vertices : (V, 3), faces : (F, 3)."""
    out = np.empty(len(points))
    for k, p in enumerate(points):
        a, b, c = (vertices[faces[:, i]] - p for i in range(3))
        la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
        det = np.einsum("ij,ij->i", a, np.cross(b, c))
        den = (
            la * lb * lc
            + np.einsum("ij,ij->i", a, b) * lc
            + np.einsum("ij,ij->i", b, c) * la
            + np.einsum("ij,ij->i", c, a) * lb
        )
        out[k] = np.sum(2.0 * np.arctan2(det, den)) / (4.0 * np.pi)
    return out


def inside_surface(joints: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(20,) bool: each joint inside the closed surface (|winding number| > 0.5; the sign
    does not matter, so an inward-wound scan counts the same)."""
    return np.abs(winding_numbers(joints, vertices, faces)) > 0.5


def bone_length_cv(joints: np.ndarray) -> np.ndarray:
    """(19,) coefficient of variation of each bone's length over joints (T, 20, 3)."""
    from stc_service.skeleton.joints import BONES

    lengths = np.array([np.linalg.norm(joints[:, c] - joints[:, p], axis=1) for p, c in BONES])
    return lengths.std(axis=1) / lengths.mean(axis=1)
