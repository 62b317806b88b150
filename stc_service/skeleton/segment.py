"""Segment a body mesh into the 15 semantic patches of the STC method.

Route (STC_METHOD.md section 1, geometric): geodesic centre -> extremities as the most
persistent maxima of geodesic distance from it (five on a free body; a hand fused to the
trunk is no extremity and leaves its arm out) -> head = the widest tip (its ring radius a
few cm in), feet = the two tips geodesically farthest from the head, hands = the others
(cross-checked against "head = smallest sum of distances", which wins when the widest
is hardly wider or gives no body layout; a head tip that measured no head girth moves to the
crown, ``crown.crown_tip``) -> left/right from the body
(toes point forward, up x forward = left; the caller's facing only as fallback) -> limbs
cut along geodesic level sets from each extremity, at fractions of a per-limb scale (for
arms the geometric mean of half the hand-to-hand geodesic and a head-to-hand estimate, for
legs half the foot-to-foot one, head-to-feet for the head and trunk; the head-based
estimate alone where fused limbs shortcut the pair geodesic).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from stc_service.skeleton.crown import crown_tip
from stc_service.skeleton.geodesic import (
    Ring,
    geodesic_centre,
    level_set_rings,
    persistent_maxima,
    ring_from_points,
    ring_through_edge,
    robust_circle_centre,
)
from stc_service.skeleton.mesh import BodyMesh, MeshRejected, edge_graph, vertex_normals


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

    Arm cuts are fractions of the arm scale, leg cuts of the leg scale, head and torso cuts
    of the head scale (mean head-to-foot geodesic), all measured from the extremity.  The
    arm (leg) scale blends half the hand-to-hand (foot-to-foot) geodesic with the
    head-to-hand (head-to-foot) geodesic times ``arm_per_head_hand`` / ``leg_per_head_foot``
    (``*_pair_weight``; legs use the pair alone): armpit webbing shortens the pair
    geodesic, deep squats the head-based ones.  When the pair geodesic is clearly short
    (fused limbs), the head-based estimate alone is used.  Ratios are means over the clean
    calibration frames of ``benchmarks/bench_skeleton.py`` (MakeHuman body, four shapes, 48
    frames).
    """

    min_extremity_persistence: float = 0.14
    min_body_extent: float = 0.6
    max_body_extent: float = 3.0
    max_graph_vertices: int = 30000
    girth_depth: float = 0.12
    """metres from a tip where its girth (ring radius) is measured: the head is the widest"""
    wrist_cut: float = 0.25
    elbow_cut: float = 0.54
    shoulder_cut: float = 0.795
    ankle_cut: float = 0.25
    knee_cut: float = 0.62
    hip_cut: float = 0.9
    neck_cut: float = 0.175
    torso_split: float = 0.38
    arm_per_head_hand: float = 0.7335
    leg_per_head_foot: float = 0.5021
    min_scale_ratio: float = 0.93
    """hand-to-hand (foot-to-foot) below this fraction of its head-based estimate is a
    shortcut through fused limbs; the head-based estimate is used instead"""
    arm_pair_weight: float = 0.5
    """weight of half hand-to-hand against the head-based estimate in the arm scale
    (weighted geometric mean).  On the clean calibration frames 0.5 gives the steadiest
    joint fractions: CV of the best-fitting ring level over the 48 frames, wrist / elbow /
    shoulder 2.2 / 1.9 / 1.6 % (pair only 2.9 / 2.8 / 2.3 %, head only 3.0 / 2.6 / 2.7 %)"""
    leg_pair_weight: float = 1.0
    """the same for the leg scale.  For legs the blend did not steady the knee's level
    (CV 3.1 % against 3.0 % from the pair alone), and on the product's reconstructed meshes
    (50 views, arm-stretch) it moved the knees up the thigh: per-frame MPJPE 2.70 cm with
    the pair alone, 2.94 cm blended at 0.5"""
    max_limb_ring_radius: float = 0.2
    """fraction of the limb scale; a wider ring halfway down a limb is not a limb"""


@dataclass(frozen=True)
class LimbField:
    """Geodesic distance field from one extremity.

    tip : int vertex; distance : (N,) float; path : (P,) int vertices of the shortest path
    from the tip towards the trunk (to the head for limbs, to the centre for the head);
    scale : float, the limb's length unit (metres); persistence : of the tip's maximum.
    """

    tip: int
    distance: np.ndarray
    path: np.ndarray
    scale: float
    persistence: float
    face_range: np.ndarray
    """(2, F) float, min and max distance over each face's vertices (ring look-ups;
    :func:`face_range`)"""


GIVEN_FACING_USED = "feet do not agree on a forward direction; used the given facing"
HEAD_FROM_CENTRAL = (
    "the head is the most central extremity, not the widest (its tip may sit in the face)"
)


@dataclass(frozen=True)
class Segmentation:
    """Result of :func:`segment_body` on the working (cleaned, maybe coarsened) mesh.

    limbs : one :class:`LimbField` per :class:`Limb` (None for a hand that is not an
        extremity, e.g. fused to the body), left/right resolved
    labels : (N,) int Part values of the working mesh's vertices
    forward : (3,) float unit horizontal facing the body was found to have
    """

    mesh: BodyMesh
    graph: sp.csr_matrix
    centre: int
    limbs: tuple[LimbField | None, ...]
    labels: np.ndarray
    forward: np.ndarray
    sixth_persistence: float
    problems: tuple[str, ...]
    normals: np.ndarray
    """(N, 3) float, outward unit vertex normals of the working mesh"""

    @property
    def head_from_central(self) -> bool:
        """The head tip was chosen as the most central extremity: its girth did not show."""
        return HEAD_FROM_CENTRAL in self.problems or HEAD_FROM_UPRIGHT in self.problems

    @property
    def sides_from_given_facing(self) -> bool:
        """Left/right were decided by the caller's facing, not by the body's feet."""
        return GIVEN_FACING_USED in self.problems

    def ring(self, limb: Limb, fraction: float, merge: float = 0.0) -> Ring | None:
        """Level-set ring of ``limb`` at ``fraction`` of its scale from the tip."""
        field = self.limbs[limb]
        if field is None:
            return None
        return limb_ring(self.mesh, field, fraction * field.scale, merge * field.scale)

    def tube_ring(
        self, limb: Limb, fraction: float, expected_radius: float, growth: float, trim: float
    ) -> tuple[Ring | None, bool]:
        """The limb's ring at ``fraction``, trimmed to the limb where it is webbed.

        A ring wider than ``growth * expected_radius`` (metres) runs onto whatever the
        limb touches (trunk, other thigh).  Its points are then kept only within
        ``trim * expected_radius`` of the limb's axis, first guessed one expected radius
        inside the surface from the tip-to-trunk path, then re-centred twice.
        Returns (ring, was_trimmed).
        """
        ring = self.ring(limb, fraction)
        field = self.limbs[limb]
        if ring is None or field is None or ring.radius <= growth * expected_radius:
            return ring, False
        level = fraction * field.scale
        k = int(np.searchsorted(field.distance[field.path], level, side="left"))
        on_path = int(field.path[min(max(k, 0), len(field.path) - 1)])
        centre = self.mesh.vertices[on_path] - expected_radius * self.normals[on_path]
        kept = ring
        for _ in range(3):
            close = np.linalg.norm(ring.points - centre, axis=1) < trim * expected_radius
            if not close.any():
                return ring, False
            kept = ring_from_points(ring.points[close], ring.weights[close])
            centre = kept.centroid
        circle = robust_circle_centre(kept.points, kept.weights, expected_radius)
        if circle is not None and np.linalg.norm(circle - kept.centroid) < expected_radius:
            kept = Ring(
                circle, kept.length, kept.radius, kept.elongation, kept.points, kept.weights
            )
        return kept, True


HOLE_GAP = 0.03
"""metres: level-set pieces this close to a ring are the same ring broken by a hole"""


def limb_ring(
    mesh: BodyMesh, field: LimbField, level: float, merge_radius: float = 0.0
) -> Ring | None:
    """The ring {distance = level} that the limb's tip-to-trunk path crosses (pieces of it
    split by holes in the mesh joined back)."""
    d = field.distance
    path_d = d[field.path]
    k = int(np.searchsorted(path_d, level, side="left"))
    if k <= 0 or k >= len(field.path):
        return None
    edge = (int(field.path[k - 1]), int(field.path[k]))
    near = (field.face_range[0] < level) & (field.face_range[1] >= level)
    return ring_through_edge(
        mesh.vertices, mesh.faces[near], d, level, edge, merge_radius, HOLE_GAP
    )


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

    Returns (centre, maxima (K,) int, persistence (K,) float), most persistent first,
    all maxima (not only those above the threshold).
    """
    centre = geodesic_centre(graph, vertices)
    dist = dijkstra(graph, directed=False, indices=centre)
    maxima, pers = persistent_maxima(graph, dist)
    return centre, maxima, pers


def face_range(distance: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """distance (N,) at the vertices, faces (F, 3) -> (2, F): each face's smallest and
    largest distance (column by column: a reduction along an axis of 3 is several times
    slower, for the same values)."""
    a, b, c = (distance[faces[:, i]] for i in range(3))
    return np.stack([np.minimum(np.minimum(a, b), c), np.maximum(np.maximum(a, b), c)])


def tip_girth(
    mesh: BodyMesh, distance: np.ndarray, depth: float, ranges: np.ndarray | None = None
) -> float:
    """Radius of the widest level-set ring ``depth`` metres from a tip (0 if none).

    ranges : (2, F) ``face_range(distance, mesh.faces)``, if already known
    """
    low, high = face_range(distance, mesh.faces) if ranges is None else ranges
    near = (low < depth) & (high >= depth)
    rings = level_set_rings(mesh.vertices, mesh.faces[near], distance, depth)
    return max((r.radius for r in rings if r.length > 0), default=0.0)


@dataclass(frozen=True)
class ExtremityLabels:
    """Which candidate extremity is what (indices into the candidate list)."""

    head: int
    hands: tuple[int, ...]
    feet: tuple[int, int]
    problems: tuple[str, ...]


CLEAR_HEAD_GIRTH = 1.3
"""a head tip whose girth is below this times every other tip's measured no head"""


UPSIDE_DOWN_M = 0.5
"""metres: a layout whose head tip lies this far below the middle of its two feet tips is
upside down.  The world is +z up: a standing, squatting, kicking or bending person keeps the
head above the feet (over the protocol's 675 frames by 1.04 m at least), a person lying down
about level with them; a foot taken for the head puts it at the floor and a raised hand among
the feet (arm-stretch read upside down on a reconstruction, docs/skeleton-method.md)"""
HEAD_FROM_UPRIGHT = "the widest extremity gives an upside-down body: the head is the upright one"


def label_extremities(
    pairwise: np.ndarray, girth: np.ndarray, heights: np.ndarray | None = None
) -> ExtremityLabels:
    """Head, hands and feet among 3-5 extremities.

    pairwise : (K, K) geodesic distances, girth : (K,) ring radius near each tip, heights :
    (K,) world z of each tip (+z up) or None (no up/down check).
    Head = the widest tip, cross-checked with the most central one (smallest sum of
    distances) when all five are there; feet = the two tips farthest from the head; hands
    = the others, which must be clearly nearer the head than the feet.  When the widest
    tip is hardly wider than the rest (a tip in the mouth or under the chin measures no
    head girth) or gives no body layout, the central tip is tried as the head.  With
    ``heights``, a layout whose head lies more than :data:`UPSIDE_DOWN_M` below the middle of
    its feet is never returned: the other tips are tried as the head, widest first.  Raises
    :class:`MeshRejected` when no candidate gives an (upright) body layout.
    """
    k = len(girth)
    problems: list[str] = []
    widest = int(np.argmax(girth))
    runner_up = max((girth[i] for i in range(k) if i != widest), default=0.0)
    clearly_widest = girth[widest] >= CLEAR_HEAD_GIRTH * runner_up
    candidates = [widest]
    if k == 5:
        central = int(np.argmin(pairwise.sum(axis=1)))
        if central != widest:
            problems.append(
                "the widest extremity is not the most central one: head label uncertain"
            )
            candidates = [widest, central] if clearly_widest else [central, widest]
    if not clearly_widest:
        problems.append(
            f"head hardly wider than a hand or foot ({girth[widest]:.3f} vs {runner_up:.3f} m)"
        )
    failures: list[str] = []
    upside_down = False

    def layout(head: int) -> ExtremityLabels | None:
        nonlocal upside_down
        others = sorted((i for i in range(k) if i != head), key=lambda i: pairwise[head, i])
        feet = (others[-1], others[-2])
        hands = tuple(others[:-2])
        nearest_foot = min(pairwise[head, feet[0]], pairwise[head, feet[1]])
        far = [h for h in hands if pairwise[head, h] > 0.8 * nearest_foot]
        if far:
            failures.append(
                f"three extremities are about as far from the head as feet are "
                f"({pairwise[head, far[0]]:.2f} vs {nearest_foot:.2f} m)"
            )
            return None
        if heights is not None:
            drop = 0.5 * (heights[feet[0]] + heights[feet[1]]) - heights[head]
            if drop > UPSIDE_DOWN_M:
                upside_down = True
                failures.append(f"the head would lie {drop:.2f} m below the feet")
                return None
        return ExtremityLabels(head, hands, feet, ())

    for head in candidates:
        found = layout(head)
        if found is not None:
            if head != widest:
                problems.append(HEAD_FROM_CENTRAL)
            return ExtremityLabels(found.head, found.hands, found.feet, tuple(problems))
    if upside_down:
        # a foot read as the head (and a raised hand as a foot): the other tips, widest first
        for head in sorted((i for i in range(k) if i not in candidates), key=lambda i: -girth[i]):
            found = layout(head)
            if found is not None:
                problems.append(HEAD_FROM_UPRIGHT)
                return ExtremityLabels(found.head, found.hands, found.feet, tuple(problems))
        below = next(f for f in failures if "below the feet" in f)
        raise MeshRejected(
            f"{below}: every layout that fits a body is upside down (the world is +z up)"
        )
    raise MeshRejected(f"{failures[0]}: the layout fits no body")


def _horizontal(v: np.ndarray) -> np.ndarray:
    return np.array([v[0], v[1], 0.0])


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 0 else v


def _body_forward(
    mesh: BodyMesh, legs: tuple[LimbField, LimbField], facing: np.ndarray, params: SegmentParams
) -> tuple[np.ndarray, list[str]]:
    """Forward from the feet (ankle ring -> toe tip); ``facing`` where the feet disagree."""
    toe_dirs = []
    for leg in legs:
        ring = limb_ring(mesh, leg, params.ankle_cut * leg.scale)
        if ring is not None:
            toe_dirs.append(_unit(_horizontal(mesh.vertices[leg.tip] - ring.centroid)))
    fallback = _unit(_horizontal(np.asarray(facing, dtype=np.float64)))
    if np.linalg.norm(fallback) == 0:
        fallback = np.array([0.0, 1.0, 0.0])
    if len(toe_dirs) == 2 and float(toe_dirs[0] @ toe_dirs[1]) > 0.0:
        est = _unit(toe_dirs[0] + toe_dirs[1])
        if np.linalg.norm(est) > 0:
            return est, []
    return fallback, [GIVEN_FACING_USED]


def resolve_sides(
    mesh: BodyMesh,
    arms: tuple[LimbField, ...],
    legs: tuple[LimbField, LimbField],
    facing: np.ndarray,
    params: SegmentParams,
) -> tuple[
    tuple[LimbField | None, LimbField | None], tuple[LimbField, LimbField], np.ndarray, list[str]
]:
    """Order arms and legs as (left, right) and estimate the body's forward direction.

    The left leg is the one whose upper thigh lies on the up x forward side; an arm is
    left when its upper arm lies on the left of the hip midpoint (two arms: the one more
    to the left).  A missing arm is None.
    """
    forward, problems = _body_forward(mesh, legs, facing, params)
    left_axis = np.cross(np.array([0.0, 0.0, 1.0]), forward)

    def root_point(field: LimbField, cut: float) -> np.ndarray:
        ring = limb_ring(mesh, field, 0.85 * cut * field.scale)
        return ring.centroid if ring is not None else mesh.vertices[field.tip]

    hip_l, hip_r = (root_point(leg, params.hip_cut) for leg in legs)
    if float((hip_l - hip_r) @ left_axis) < 0:
        legs = (legs[1], legs[0])
        hip_l, hip_r = hip_r, hip_l
    # horizontal only: a striding leg puts one thigh ring much lower than the other
    lateral = _horizontal(hip_l - hip_r)
    lateral_cos = float(_unit(lateral) @ left_axis)
    if lateral_cos < 0.3:
        problems.append(
            f"hips nearly in line with the facing direction (cos {lateral_cos:.2f}): "
            "left/right of the legs uncertain"
        )
    mid_hips = 0.5 * (hip_l + hip_r)
    shoulders = [root_point(arm, params.shoulder_cut) for arm in arms]
    left_arm: LimbField | None = None
    right_arm: LimbField | None = None
    if len(arms) == 2:
        sh_lateral = _horizontal(shoulders[0] - shoulders[1])
        left_arm, right_arm = (
            (arms[0], arms[1]) if float(sh_lateral @ lateral) >= 0 else (arms[1], arms[0])
        )
        if abs(float(_unit(sh_lateral) @ _unit(lateral))) < 0.3:
            problems.append("shoulder line far from the hip line: left/right of the arms uncertain")
    elif len(arms) == 1:
        if float(_horizontal(shoulders[0] - mid_hips) @ lateral) >= 0:
            left_arm = arms[0]
        else:
            right_arm = arms[0]
    return (left_arm, right_arm), legs, forward, problems


def label_patches(
    seg_limbs: tuple[LimbField | None, ...], n_vertices: int, params: SegmentParams
) -> np.ndarray:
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
    present = [limb for limb in Limb if seg_limbs[limb] is not None]
    rel = np.full((len(Limb), n_vertices), np.inf)
    for limb in present:
        field = seg_limbs[limb]
        assert field is not None
        rel[limb] = field.distance / (cuts[limb][-1] * field.scale)
    owner = np.argmin(rel, axis=0)
    inside = rel[owner, np.arange(n_vertices)] < 1.0
    head = seg_limbs[Limb.HEAD]
    assert head is not None
    labels = np.where(
        head.distance < params.torso_split * head.scale, Part.UPPER_TORSO, Part.LOWER_TORSO
    )
    for limb in present:
        field = seg_limbs[limb]
        assert field is not None
        sel = inside & (owner == limb)
        bounds = np.asarray(cuts[limb]) * field.scale
        which = np.searchsorted(bounds, field.distance[sel], side="right")
        labels[sel] = np.asarray(LIMB_PARTS[limb])[np.minimum(which, len(bounds) - 1)]
    return labels.astype(np.int64)


def _limb_scale(
    pair: float, from_head: float, pair_weight: float, params: SegmentParams, what: str
) -> tuple[float, list[str]]:
    """One limb's scale (m) from half its pair geodesic and its head-based estimate.

    A pair geodesic below ``min_scale_ratio`` of the estimate is a shortcut (``what`` says
    through which limbs) and the estimate is used alone; otherwise the two blend as a
    geometric mean weighted ``pair_weight`` towards the pair.
    """
    if pair < params.min_scale_ratio * from_head:
        return from_head, [f"{what} ({2 * pair:.2f} m); scale from the head"]
    return float(pair**pair_weight * from_head ** (1.0 - pair_weight)), []


def _scales(
    pairwise: np.ndarray, lab: ExtremityLabels, params: SegmentParams
) -> tuple[float, float, float, list[str]]:
    """(arm, leg, head) scales in metres, with head-based fallbacks for shortcuts."""
    h, (f0, f1) = lab.head, lab.feet
    head_foot = 0.5 * float(pairwise[h, f0] + pairwise[h, f1])
    leg, problems = _limb_scale(
        0.5 * float(pairwise[f0, f1]),
        params.leg_per_head_foot * head_foot,
        params.leg_pair_weight,
        params,
        "foot-to-foot geodesic is short: legs fused or webbed low",
    )
    if not lab.hands:
        return 0.0, leg, head_foot, problems
    arm_guess = params.arm_per_head_hand * float(np.mean([pairwise[h, k] for k in lab.hands]))
    if len(lab.hands) < 2:
        return arm_guess, leg, head_foot, problems
    arm, arm_problems = _limb_scale(
        0.5 * float(pairwise[lab.hands[0], lab.hands[1]]),
        arm_guess,
        params.arm_pair_weight,
        params,
        "hand-to-hand geodesic is short: arms fused to the body",
    )
    return arm, leg, head_foot, problems + arm_problems


CROWN_GIRTH_GAIN = 1.3
"""the crown tip replaces it only when its own girth is this much wider"""
HEAD_TIP_ON_CROWN = "the head extremity lay in the face; its tip moved to the crown"


def _tip_on_crown(
    mesh: BodyMesh,
    graph: sp.csr_matrix,
    tips: np.ndarray,
    lab: ExtremityLabels,
    dist: np.ndarray,
    pred: np.ndarray,
    ranges: list[np.ndarray],
    girth: np.ndarray,
    params: SegmentParams,
) -> bool:
    """Move the head tip (``tips[lab.head]``) to the crown (:func:`crown.crown_tip`) when
    the crown's ring is clearly wider than the old tip's; updates ``tips``, ``dist``,
    ``pred``, ``ranges`` and ``girth`` in place.  Returns whether it moved."""
    head, (f0, f1) = lab.head, lab.feet
    scale = 0.5 * float(dist[head, tips[f0]] + dist[head, tips[f1]])
    crown = crown_tip(dist[head], dist[f0] + dist[f1], scale)
    if crown is None or crown == int(tips[head]):
        return False
    d_new, p_new = dijkstra(graph, directed=False, indices=crown, return_predecessors=True)
    r_new = face_range(d_new, mesh.faces)
    g_new = tip_girth(mesh, d_new, params.girth_depth, r_new)
    if g_new < CROWN_GIRTH_GAIN * girth[head]:
        return False
    tips[head], dist[head], pred[head], ranges[head], girth[head] = (
        crown,
        d_new,
        p_new,
        r_new,
        g_new,
    )
    return True


def segment_body(mesh: BodyMesh, params: SegmentParams, facing: np.ndarray) -> Segmentation:
    """Extremities, limb distance fields, sides and patch labels of a cleaned body mesh.

    A hand fused to the body (no persistent extremity) leaves its arm out (None).
    Raises :class:`MeshRejected` when the mesh is not a person: size, fewer than three
    persistent extremities, a layout no body has, limbs that are not tubes.
    """
    check_size(mesh.vertices, params)
    graph = edge_graph(mesh.vertices, mesh.faces)
    centre, maxima, pers = find_extremities(graph, mesh.vertices, params)
    strong = pers >= params.min_extremity_persistence
    n_strong = int(strong.sum())
    shown = ", ".join(f"{p:.2f}" for p in pers[:6])
    if n_strong < 3:
        raise MeshRejected(
            f"found {n_strong} persistent extremities (a body has 5: head, two hands, two feet; "
            f"persistence in m: {shown}): not a person"
        )
    problems: list[str] = []
    sixth = float(pers[5]) if len(pers) > 5 else 0.0
    if n_strong > 5:
        problems.append(f"a sixth persistent extremity ({sixth:.2f} m): a prop, or a limb split")
    if n_strong < 5:
        problems.append(
            f"only {n_strong} persistent extremities (persistence in m: {shown}): "
            "a hand fused to the body?"
        )
    tips = maxima[: min(n_strong, 5)].copy()
    dist, pred = dijkstra(graph, directed=False, indices=tips, return_predecessors=True)
    pairwise = dist[:, tips]
    if not np.isfinite(pairwise).all():
        raise MeshRejected("extremities are not connected on the mesh graph")
    ranges = [face_range(dist[k], mesh.faces) for k in range(len(tips))]
    girth = np.array(
        [tip_girth(mesh, dist[k], params.girth_depth, ranges[k]) for k in range(len(tips))]
    )
    lab = label_extremities(pairwise, girth, mesh.vertices[tips, 2])
    problems += list(lab.problems)
    others = max((float(g) for i, g in enumerate(girth) if i != lab.head), default=0.0)
    if girth[lab.head] < CLEAR_HEAD_GIRTH * others:
        moved = _tip_on_crown(mesh, graph, tips, lab, dist, pred, ranges, girth, params)
        if moved:
            problems.append(HEAD_TIP_ON_CROWN)
            pairwise = dist[:, tips]
    arm_scale, leg_scale, head_scale, scale_problems = _scales(pairwise, lab, params)
    problems += scale_problems
    head_tip = int(tips[lab.head])

    def field(k: int, scale: float) -> LimbField:
        # limbs run towards the head: a hand fused to the hip must not lead the path there
        target = centre if k == lab.head else head_tip
        return LimbField(
            tip=int(tips[k]),
            distance=dist[k],
            path=_path(pred[k], int(tips[k]), target),
            scale=scale,
            persistence=float(pers[k]),
            face_range=ranges[k],
        )

    arms = tuple(field(k, arm_scale) for k in lab.hands)
    legs = (field(lab.feet[0], leg_scale), field(lab.feet[1], leg_scale))
    for limb_field, cut in [(a, params.elbow_cut) for a in arms] + [
        (g, params.knee_cut) for g in legs
    ]:
        ring = limb_ring(mesh, limb_field, cut * limb_field.scale)
        if ring is None or ring.radius > params.max_limb_ring_radius * limb_field.scale:
            radius = "none" if ring is None else f"{ring.radius:.2f} m"
            raise MeshRejected(
                f"extremity at {np.round(mesh.vertices[limb_field.tip], 2).tolist()} "
                "is not the end "
                f"of a limb (ring radius {radius} halfway along): not a person"
            )
    (arm_l, arm_r), legs, forward, side_problems = resolve_sides(mesh, arms, legs, facing, params)
    problems += side_problems
    limbs = (field(lab.head, head_scale), arm_l, arm_r, legs[0], legs[1])
    labels = label_patches(limbs, mesh.n_vertices, params)
    normals = vertex_normals(mesh.vertices, mesh.faces)
    return Segmentation(
        mesh, graph, centre, limbs, labels, forward, sixth, tuple(problems), normals
    )


def patch_adjacency(labels: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Which patches share a mesh edge.  labels : (N,) int, faces : (F,3) -> (P, P) bool."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    la, lb = labels[e[:, 0]], labels[e[:, 1]]
    ok = (la != lb) & (la >= 0) & (lb >= 0)
    adj = np.zeros((N_PARTS, N_PARTS), dtype=bool)
    adj[la[ok], lb[ok]] = True
    return adj | adj.T
