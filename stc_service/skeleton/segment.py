"""Segment a body mesh into the 14 semantic patches of the STC method.

Route (STC_METHOD.md section 1, geometric): geodesic centre -> extremities as the five
most persistent maxima of geodesic distance from it -> head, hands, feet from their
pairwise geodesic distances -> left/right from the body (toes point forward, up x forward
= left) with the caller's facing as fallback -> limbs cut along geodesic level sets from
each extremity, at fractions of a per-limb scale (half the hand-to-hand geodesic for arms,
half the foot-to-foot one for legs, head-to-feet for the head and trunk).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from stc_service.skeleton.geodesic import (
    Ring,
    geodesic_centre,
    persistent_maxima,
    ring_through_edge,
)
from stc_service.skeleton.mesh import BodyMesh, MeshRejected, edge_graph


class Part(enum.IntEnum):
    """Semantic patches; ``labels`` use these values and ``UNLABELLED`` (-1)."""

    HEAD = 0
    UPPER_TORSO = 1
    LOWER_TORSO = 2
    UPPER_ARM_L = 3
    FOREARM_L = 4
    HAND_L = 5
    UPPER_ARM_R = 6
    FOREARM_R = 7
    HAND_R = 8
    THIGH_L = 9
    SHIN_L = 10
    FOOT_L = 11
    THIGH_R = 12
    SHIN_R = 13
    FOOT_R = 14


UNLABELLED = -1
N_PARTS = len(Part)


class Limb(enum.IntEnum):
    """The five extremities, in the order distance fields are stored."""

    HEAD = 0
    ARM_L = 1
    ARM_R = 2
    LEG_L = 3
    LEG_R = 4


LIMB_PARTS: dict[Limb, tuple[Part, ...]] = {
    Limb.HEAD: (Part.HEAD,),
    Limb.ARM_L: (Part.HAND_L, Part.FOREARM_L, Part.UPPER_ARM_L),
    Limb.ARM_R: (Part.HAND_R, Part.FOREARM_R, Part.UPPER_ARM_R),
    Limb.LEG_L: (Part.FOOT_L, Part.SHIN_L, Part.THIGH_L),
    Limb.LEG_R: (Part.FOOT_R, Part.SHIN_R, Part.THIGH_R),
}
"""Patches of each limb from the extremity inwards."""


@dataclass(frozen=True)
class SegmentParams:
    """Settings of the segmentation; lengths in metres, cuts as fractions of limb scales.

    Arm cuts are fractions of half the hand-to-hand geodesic, leg cuts of half the
    foot-to-foot geodesic, head and torso cuts of the head-to-feet geodesic (all measured
    from the extremity).  Defaults calibrated on the MakeHuman body (see bench_skeleton).
    """

    min_extremity_persistence: float = 0.14
    min_body_extent: float = 0.6
    max_body_extent: float = 3.0
    max_graph_vertices: int = 30000
    wrist_cut: float = 0.23
    elbow_cut: float = 0.50
    shoulder_cut: float = 0.80
    ankle_cut: float = 0.20
    knee_cut: float = 0.55
    hip_cut: float = 0.98
    neck_cut: float = 0.14
    torso_split: float = 0.38
    merge_radius: float = 0.08
    """fraction of the limb scale within which level-set pieces join the limb's ring"""
    max_limb_ring_radius: float = 0.2
    """fraction of the limb scale; a wider ring halfway down a limb is not a limb"""


@dataclass(frozen=True)
class LimbField:
    """Geodesic distance field from one extremity.

    tip : int vertex; distance : (N,) float; path : (P,) int vertices of the shortest path
    from the tip to the geodesic centre; scale : float, the limb's length unit (metres).
    """

    tip: int
    distance: np.ndarray
    path: np.ndarray
    scale: float
    persistence: float
    face_range: np.ndarray
    """(F, 2) float, min and max distance over each face's vertices (ring look-ups)"""


@dataclass(frozen=True)
class Segmentation:
    """Result of :func:`segment_body` on the working (cleaned, maybe coarsened) mesh.

    labels : (N,) int Part values (UNLABELLED never occurs on the working mesh)
    limbs : one :class:`LimbField` per :class:`Limb`, left/right already resolved
    forward : (3,) float unit horizontal facing the body was found to have
    """

    mesh: BodyMesh
    graph: sp.csr_matrix
    centre: int
    limbs: tuple[LimbField, ...]
    labels: np.ndarray
    forward: np.ndarray
    sixth_persistence: float
    problems: tuple[str, ...]

    def ring(self, limb: Limb, fraction: float, merge: float = 0.0) -> Ring | None:
        """Level-set ring of ``limb`` at ``fraction`` of its scale from the tip."""
        field = self.limbs[limb]
        return limb_ring(self.mesh, field, fraction * field.scale, merge * field.scale)


def limb_ring(mesh: BodyMesh, field: LimbField, level: float, merge_radius: float = 0.0) -> Ring | None:
    """The ring {distance = level} that the limb's tip-to-centre path crosses."""
    d = field.distance
    path_d = d[field.path]
    k = int(np.searchsorted(path_d, level, side="left"))
    if k <= 0 or k >= len(field.path):
        return None
    edge = (int(field.path[k - 1]), int(field.path[k]))
    near = (field.face_range[:, 0] < level) & (field.face_range[:, 1] >= level)
    return ring_through_edge(mesh.vertices, mesh.faces[near], d, level, edge, merge_radius)


def _path(predecessors: np.ndarray, source: int, target: int) -> np.ndarray:
    """Vertices from ``source`` to ``target`` along a Dijkstra predecessor row."""
    out = [target]
    while out[-1] != source:
        nxt = int(predecessors[out[-1]])
        if nxt < 0:
            break
        out.append(nxt)
    return np.asarray(out[::-1], dtype=np.int64)


def check_size(vertices: np.ndarray, params: SegmentParams) -> None:
    """Reject meshes whose extent cannot be a person in metres."""
    extent = float(np.ptp(vertices, axis=0).max())
    if not params.min_body_extent <= extent <= params.max_body_extent:
        raise MeshRejected(
            f"mesh extent {extent:.3g} is outside [{params.min_body_extent}, "
            f"{params.max_body_extent}] m: not a person, or not in metres (check --units)"
        )


def find_extremities(
    graph: sp.csr_matrix, vertices: np.ndarray, params: SegmentParams
) -> tuple[int, np.ndarray, np.ndarray]:
    """Geodesic centre and the persistent maxima of distance from it.

    Returns (centre, maxima (K,) int, persistence (K,) float), most persistent first, with
    K >= 5; raises :class:`MeshRejected` when fewer than five reach the threshold.
    """
    centre = geodesic_centre(graph, vertices)
    dist = dijkstra(graph, directed=False, indices=centre)
    maxima, pers = persistent_maxima(graph, dist)
    n_strong = int((pers >= params.min_extremity_persistence).sum())
    if n_strong < 5:
        shown = ", ".join(f"{p:.2f}" for p in pers[:6])
        raise MeshRejected(
            f"found {n_strong} persistent extremities (need 5: head, two hands, two feet; "
            f"persistence in m: {shown}): not a person, or limbs fused to the body"
        )
    return centre, maxima, pers


def label_extremities(pairwise: np.ndarray) -> tuple[int, tuple[int, int], tuple[int, int]]:
    """Head, hands and feet among five extremities from their geodesic distances.

    pairwise : (5, 5) float.  Head = smallest sum of distances to the other four; hands =
    the two nearest the head.  Returns (head, (hand, hand), (foot, foot)) as row indices.
    """
    head = int(np.argmin(pairwise.sum(axis=1)))
    others = [k for k in range(5) if k != head]
    by_head = sorted(others, key=lambda k: pairwise[head, k])
    return head, (by_head[0], by_head[1]), (by_head[2], by_head[3])


def check_person_layout(pairwise: np.ndarray, head: int, hands: tuple[int, int], feet: tuple[int, int]) -> None:
    """Reject extremity layouts no body has (e.g. a box's corners)."""
    arm = 0.5 * pairwise[hands[0], hands[1]]
    leg = 0.5 * pairwise[feet[0], feet[1]]
    head_hand = max(pairwise[head, hands[0]], pairwise[head, hands[1]])
    head_foot = min(pairwise[head, feet[0]], pairwise[head, feet[1]])
    ratio = arm / max(leg, 1e-9)
    if not 0.5 <= ratio <= 1.6:
        raise MeshRejected(
            f"half hand-to-hand / half foot-to-foot geodesic = {ratio:.2f} (a body has 0.7-1.1): "
            "the extremities do not look like hands and feet"
        )
    if head_foot < 1.2 * head_hand:
        raise MeshRejected(
            f"head-to-foot geodesic {head_foot:.2f} m is not longer than head-to-hand "
            f"{head_hand:.2f} m: the extremities do not look like a head, hands and feet"
        )


def _horizontal(v: np.ndarray) -> np.ndarray:
    return np.array([v[0], v[1], 0.0])


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 0 else v


def resolve_sides(
    mesh: BodyMesh,
    arms: tuple[LimbField, LimbField],
    legs: tuple[LimbField, LimbField],
    facing: np.ndarray,
    params: SegmentParams,
) -> tuple[tuple[LimbField, LimbField], tuple[LimbField, LimbField], np.ndarray, list[str]]:
    """Order arms and legs as (left, right) and estimate the body's forward direction.

    Forward comes from the feet (ankle ring -> toe tip), the caller's ``facing`` only when
    the feet disagree or point up.  The left leg is the one whose upper thigh lies on the
    up x forward side; the left arm the one whose upper arm lies on the left hip's side.
    """
    problems: list[str] = []
    up = np.array([0.0, 0.0, 1.0])
    toe_dirs = []
    for leg in legs:
        ring = limb_ring(mesh, leg, params.ankle_cut * leg.scale)
        if ring is not None:
            toe_dirs.append(_unit(_horizontal(mesh.vertices[leg.tip] - ring.centroid)))
    fallback = _unit(_horizontal(np.asarray(facing, dtype=np.float64)))
    forward = fallback
    if len(toe_dirs) == 2 and float(toe_dirs[0] @ toe_dirs[1]) > 0.0:
        est = _unit(toe_dirs[0] + toe_dirs[1])
        if np.linalg.norm(est) > 0:
            forward = est
    else:
        problems.append("feet do not agree on a forward direction; used the given facing")
    if np.linalg.norm(forward) == 0:
        forward = np.array([0.0, 1.0, 0.0])
    left_axis = np.cross(up, forward)
    hips = [limb_ring(mesh, leg, 0.85 * params.hip_cut * leg.scale) for leg in legs]
    shoulders = [limb_ring(mesh, arm, 0.85 * params.shoulder_cut * arm.scale) for arm in arms]
    hip_pos = [r.centroid if r is not None else mesh.vertices[leg.tip] for r, leg in zip(hips, legs, strict=True)]
    sh_pos = [r.centroid if r is not None else mesh.vertices[a.tip] for r, a in zip(shoulders, arms, strict=True)]
    hip_lateral = hip_pos[0] - hip_pos[1]
    if float(hip_lateral @ left_axis) < 0:
        legs = (legs[1], legs[0])
        hip_lateral = -hip_lateral
    lateral_cos = float(_unit(hip_lateral) @ left_axis)
    if lateral_cos < 0.3:
        problems.append(f"hips nearly in line with the facing direction (cos {lateral_cos:.2f}): left/right of the legs uncertain")
    sh_lateral = sh_pos[0] - sh_pos[1]
    if float(sh_lateral @ hip_lateral) < 0:
        arms = (arms[1], arms[0])
        sh_lateral = -sh_lateral
    if float(_unit(sh_lateral) @ _unit(hip_lateral)) < 0.3:
        problems.append("shoulder line far from the hip line: left/right of the arms uncertain")
    return arms, legs, forward, problems


def label_patches(seg_limbs: tuple[LimbField, ...], n_vertices: int, params: SegmentParams) -> np.ndarray:
    """Patch label per working-mesh vertex from the limb level-set cuts.

    A vertex belongs to the limb whose (distance / outer cut) is smallest and below one;
    inside the limb the inner cuts split it; the rest is torso, split by head distance.
    Returns labels : (N,) int.
    """
    cuts = {
        Limb.HEAD: (params.neck_cut,),
        Limb.ARM_L: (params.wrist_cut, params.elbow_cut, params.shoulder_cut),
        Limb.ARM_R: (params.wrist_cut, params.elbow_cut, params.shoulder_cut),
        Limb.LEG_L: (params.ankle_cut, params.knee_cut, params.hip_cut),
        Limb.LEG_R: (params.ankle_cut, params.knee_cut, params.hip_cut),
    }
    rel = np.stack([seg_limbs[limb].distance / (cuts[limb][-1] * seg_limbs[limb].scale) for limb in Limb])
    owner = np.argmin(rel, axis=0)
    inside = rel[owner, np.arange(n_vertices)] < 1.0
    head = seg_limbs[Limb.HEAD]
    labels = np.where(head.distance < params.torso_split * head.scale, Part.UPPER_TORSO, Part.LOWER_TORSO)
    for limb in Limb:
        field = seg_limbs[limb]
        sel = inside & (owner == limb)
        bounds = np.asarray(cuts[limb]) * field.scale
        which = np.searchsorted(bounds, field.distance[sel], side="right")
        labels[sel] = np.asarray(LIMB_PARTS[limb])[np.minimum(which, len(bounds) - 1)]
    return labels.astype(np.int64)


def segment_body(mesh: BodyMesh, params: SegmentParams, facing: np.ndarray) -> Segmentation:
    """Extremities, limb distance fields, sides and patch labels of a cleaned body mesh.

    Raises :class:`MeshRejected` when the mesh is not a person (size, fewer than five
    persistent extremities, an extremity layout no body has, limbs that are not tubes).
    """
    check_size(mesh.vertices, params)
    graph = edge_graph(mesh.vertices, mesh.faces)
    centre, maxima, pers = find_extremities(graph, mesh.vertices, params)
    problems: list[str] = []
    sixth = float(pers[5]) if len(pers) > 5 else 0.0
    if sixth >= params.min_extremity_persistence:
        problems.append(f"a sixth persistent extremity ({sixth:.2f} m): a prop, or a limb split")
    tips = maxima[:5]
    dist, pred = dijkstra(graph, directed=False, indices=tips, return_predecessors=True)
    pairwise = dist[:, tips]
    if not np.isfinite(pairwise).all():
        raise MeshRejected("extremities are not connected on the mesh graph")
    head, hands, feet = label_extremities(pairwise)
    check_person_layout(pairwise, head, hands, feet)
    arm_scale = 0.5 * float(pairwise[hands[0], hands[1]])
    leg_scale = 0.5 * float(pairwise[feet[0], feet[1]])
    head_scale = 0.5 * float(pairwise[head, feet[0]] + pairwise[head, feet[1]])

    def field(k: int, scale: float) -> LimbField:
        fv = dist[k][mesh.faces]
        return LimbField(
            tip=int(tips[k]),
            distance=dist[k],
            path=_path(pred[k], int(tips[k]), centre),
            scale=scale,
            persistence=float(pers[k]),
            face_range=np.stack([fv.min(axis=1), fv.max(axis=1)], axis=1),
        )

    arms = (field(hands[0], arm_scale), field(hands[1], arm_scale))
    legs = (field(feet[0], leg_scale), field(feet[1], leg_scale))
    for limb_field, cut in ((arms[0], params.elbow_cut), (arms[1], params.elbow_cut), (legs[0], params.knee_cut), (legs[1], params.knee_cut)):
        ring = limb_ring(mesh, limb_field, cut * limb_field.scale)
        if ring is None or ring.radius > params.max_limb_ring_radius * limb_field.scale:
            radius = "none" if ring is None else f"{ring.radius:.2f} m"
            raise MeshRejected(
                f"extremity at {np.round(mesh.vertices[limb_field.tip], 2).tolist()} is not the end "
                f"of a limb (ring radius {radius} halfway along): not a person"
            )
    arms, legs, forward, side_problems = resolve_sides(mesh, arms, legs, facing, params)
    problems += side_problems
    limbs = (field(head, head_scale), arms[0], arms[1], legs[0], legs[1])
    labels = label_patches(limbs, mesh.n_vertices, params)
    return Segmentation(mesh, graph, centre, limbs, labels, forward, sixth, tuple(problems))


def patch_adjacency(labels: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Which patches share a mesh edge.  labels : (N,) int, faces : (F,3) -> (P, P) bool."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    la, lb = labels[e[:, 0]], labels[e[:, 1]]
    ok = (la != lb) & (la >= 0) & (lb >= 0)
    adj = np.zeros((N_PARTS, N_PARTS), dtype=bool)
    adj[la[ok], lb[ok]] = True
    return adj | adj.T
