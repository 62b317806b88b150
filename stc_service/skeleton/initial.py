"""The initial 20-joint skeleton of one frame (STC stage 1).

``initial_skeleton(vertices, faces)`` cleans the mesh, segments it into semantic patches
(:mod:`stc_service.skeleton.segment`), checks the paper's patch graph (CShoulder = unique
max-degree patch, Waist = unique degree-3 patch; a different graph is flagged, not forced)
and places the joints:

* ``placement="rings"`` (default): limb joints at centroids of geodesic level-set rings at
  calibrated fractions of each limb's scale from its extremity.  A ring much wider than a
  clean limb's there (arm fused to the trunk, webbed crotch) is trimmed to the limb and
  re-centred by a robust circle fit.  A bent knee sits where the shin and thigh axes meet
  (its ring slides up the thigh as the knee bends); shoulder_center on the line from the
  head's centre through a low neck ring (the rings tilt with the head).  Hips come from
  the thigh axis line (the rings near the crotch are the webbed ones); shoulders from the
  upper-arm axis line, or, when those rings are webbed, from the neck in the trunk frame
  (``OWN_ARM_PLACEMENT``, for a body's own surface: webbing judged against the arm's own
  forearm, the shoulders always from the axis, moved in and forward when both upper arms are
  bulky against their forearms, and a bent elbow, like a knee, where its two bone axes meet);
  hip_center and spine from calibrated offsets in the trunk frame.  Constants in
  :class:`RingPlacement`, calibrated on the MakeHuman body
  (``benchmarks/bench_skeleton.py --calibrate``).  Then the trunk joints, the head and the
  hips move by a least-squares function of the measured body
  (:mod:`stc_service.skeleton.body_fit`, fitted on 15 bodies x 9 motions), and no joint but
  the hands and feet stays within ``min_joint_depth`` of the surface (``keep_inside``).
* ``placement="paper"``: the paper's pseudo-skeletons (patch centroids), the three-way
  split of the CShoulder patch for the shoulders, and standard completion to 20 joints.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from stc_service.skeleton.body_fit import (
    DEFAULT_BODY_CORRECTION,
    N_FEATURES,
    BodyCorrection,
    apply_correction,
    body_features,
)
from stc_service.skeleton.geodesic import Ring
from stc_service.skeleton.hull_extremities import (
    HULL_EXTREMITY_OFFSETS,
    ExtremityOffsets,
    correct_extremities,
)
from stc_service.skeleton.joints import (
    LEFT_ARM,
    LEFT_LEG,
    N_JOINTS,
    RIGHT_ARM,
    RIGHT_LEG,
    Joint,
)
from stc_service.skeleton.mesh import (
    BodyMesh,
    MeshRejected,
    clean_mesh,
    coarsen_mesh,
    winding_number,
)
from stc_service.skeleton.segment import (
    UNLABELLED,
    Limb,
    Part,
    Segmentation,
    SegmentParams,
    patch_adjacency,
    segment_body,
)
from stc_service.skeleton.surface_correction import (
    SURFACE_BODY_CORRECTION,
)

__all__ = [
    "EXPECTED_PATCH_EDGES",
    "FrameSkeleton",
    "InitialParams",
    "MeshRejected",
    "Part",
    "RingPlacement",
    "initial_skeleton",
]

Vec3 = tuple[float, float, float]
AxisLine = tuple[np.ndarray, np.ndarray, float]
"""(point (3,), unit direction (3,) away from the extremity, number of trimmed rings)"""

SIDED_JOINTS = tuple(int(j) for j in (*LEFT_ARM, *RIGHT_ARM, *LEFT_LEG, *RIGHT_LEG))
SIDES_GUESSED_CONFIDENCE = 0.3
"""Factor on the limb confidences of a frame whose left/right came from the given facing."""
HEAD_GUESSED_CONFIDENCE = 0.3
"""Factor on head and shoulder_center confidences of a frame whose head tip was not the
widest extremity."""


@dataclass(frozen=True)
class RingPlacement:
    """Calibrated constants of the ring placement (fractions of the limb scale).

    ``*_ring`` : level (fraction of the limb scale from the extremity) whose ring centroid
    is the joint.  ``*_axis`` : (from, to) levels of the rings a limb axis line is fitted
    through.  ``*_offset`` : joint minus anchor in a local frame, in limb-scale units:
    hips and shoulders (along the axis towards the trunk, outward, forward) from the knee
    / elbow; trunk joints (up, forward) in the trunk frame.
    """

    hand_ring: float = 0.15
    wrist_ring: float = 0.245
    elbow_ring: float = 0.535
    shoulder_ring: float = 0.805
    foot_ring: float = 0.115
    ankle_ring: float = 0.25
    knee_ring: float = 0.63
    head_ring: float = 0.07
    neck_line: tuple[float, float] = (0.05, 0.19)
    """head levels of the two rings whose centroids give the neck line"""
    neck_offset: float = -0.02
    """shoulder_center along the neck line from its second ring, head-scale units"""
    thigh_axis: tuple[float, float] = (0.72, 0.88)
    shin_axis: tuple[float, float] = (0.35, 0.50)
    bend_blend: tuple[float, float] = (20.0, 35.0)
    """degrees: a knee bent less than the first stays at its ring, bent more than the second
    sits where its bone axes meet, blended in between"""
    knee_bend_offset: tuple[float, float] = (-0.0397, 0.0011)
    """(shin, thigh): bone line minus ring-centroid axis towards the inside of the bend,
    limb-scale units (the calf puts the shin's centroids behind the tibia)"""
    max_bend_shift: float = 0.25
    """limb-scale units: axes meeting farther than this from the knee ring are not trusted"""
    upper_arm_axis: tuple[float, float] = (0.60, 0.72)
    hip_offset: Vec3 = (0.4425, 0.0083, -0.0204)
    shoulder_offset: Vec3 = (0.287, -0.0027, 0.0125)
    hip_center_offset: tuple[float, float] = (0.0073, 0.0027)
    spine_fraction: float = 0.255
    spine_forward: float = -0.0079
    shoulder_center_offset: tuple[float, float] = (0.0137, -0.0126)
    shoulder_trunk_offset: Vec3 = (-0.0433, 0.0932, 0.0035)
    """shoulder minus shoulder_center (up, outward, forward), head-scale units"""
    merge_radius: float = 0.08
    profile_levels: tuple[float, ...] = (0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)
    arm_radius: tuple[float, ...] = (0.0473, 0.0303, 0.0398, 0.0448, 0.0493, 0.054, 0.0668, 0.1125)
    leg_radius: tuple[float, ...] = (0.0456, 0.0541, 0.0527, 0.0641, 0.0609, 0.065, 0.0778, 0.0882)
    """typical ring radius (limb-scale units) at ``profile_levels`` on a clean body"""
    ring_growth: float = 1.35
    """a ring wider than this times the typical radius is webbed and gets trimmed"""
    ring_trim: float = 1.6
    """trimmed rings keep points within this times the typical radius of the limb axis"""
    min_joint_depth: float = 0.01
    """metres: a trunk, head or limb joint (not hands and feet) placed shallower than this
    under the surface, or outside it, moves inwards to this depth"""
    shoulder_source: Literal["auto", "axis", "trunk"] = "auto"
    """shoulders from the upper-arm axis, from the neck and trunk frame, or (auto) from the
    axis unless its rings are webbed to the trunk"""
    arm_girth_levels: tuple[float, ...] = ()
    """forearm levels whose rings measure the arm's own girth (``limb_girth``); the upper
    arm's webbing test and trim (shoulders, bent elbows) scale with it.  Empty (default): the
    typical profile alone.  ``OWN_ARM_PLACEMENT`` turns it on: better on clean meshes of
    heavy bodies, worse on visual hulls, which thicken every limb (docs/skeleton-method.md)"""
    forearm_axis: tuple[float, float] = (0.30, 0.45)
    shoulder_from_line: bool = False
    """the shoulder's offset starts from the elbow's foot on the upper arm's ring line instead
    of the elbow itself (``_place_shoulders``); False (default, and ``OWN_ARM_PLACEMENT``):
    from the elbow (held out on clean meshes the line gained 0.002 cm, and its shoulders
    jittered on a clean take: docs/skeleton-method.md)"""
    knee_shift_by_girth: bool = False
    """a bent knee's shin-axis shift (``knee_bend_offset[0]``) scales with the shin's own
    girth (its rings' radius over the typical one at ``shin_axis``): the calf, which puts
    the rings' centroids behind the tibia, is a body's own (``OWN_ARM_PLACEMENT``; False,
    the default: a visual hull thickens every limb)"""
    shoulder_bulk: tuple[float, float, float] | None = None
    """(ratio, inward, forward): a shoulder placed from the upper-arm axis moves inwards and
    forwards by these factors times the upper arms' bulk (``upper_arm_bulk``: metres of an
    upper arm's ring radius at ``bulk_levels`` beyond ``ratio`` times its forearm's; the
    smaller of the two arms').  A thick deltoid and
    biceps carry the ring line, and the shoulder with it, out and behind the humerus.  None
    (default): no shift; ``OWN_ARM_PLACEMENT`` uses ``SHOULDER_BULK`` (a visual hull thickens
    every limb; docs/skeleton-method.md, issue 11's sixth round)"""
    bulk_levels: tuple[float, ...] = (0.65, 0.70)
    bulk_in_arm_frame: bool = False
    """the ``shoulder_bulk`` shift's inward and forward directions turn with the upper arm
    (``arm_bulk_frame``): a bulky arm's rings sit towards the back and the outside of the
    *arm*, which is behind the bone with the arm hanging and below it with the arm held
    forward.  False (default): the trunk's inward and forward (issue 11's sixth round)"""
    shoulder_root: tuple[float, float] | None = None
    """(level, weight): a shoulder placed from the upper-arm axis moves ``weight`` of the way,
    along the trunk's outward direction only, to the centroid of the arm's ring at ``level``
    (its root, trimmed to the arm's own girth).  The ring line's shoulder lies too far out with
    the arm hanging and too far in with it raised, the root ring the other way round.  None
    (default): the line alone"""
    elbow_bend_offset: tuple[float, float] | None = None
    """(forearm, upper arm) axis shifts of a bent elbow, as ``knee_bend_offset`` (zero in
    ``OWN_ARM_PLACEMENT``, not fitted: an arm's centroids lie on its bones); None (default):
    the elbow stays at its ring"""


SHOULDER_BULK: tuple[float, float, float] = (1.9, 1.62, 1.47)
"""``RingPlacement.shoulder_bulk`` fitted on frame 0 of every protocol cell (15 bodies x 9
motions, 134 cells with both arms; ``benchmarks/shoulder_bulk_protocol.py``, which also fits
it per cell held out for the protocol table): upper arms of more than 1.9 forearm radii move
the shoulders 1.62 x the smaller arm's excess inwards and 1.47 x forwards."""


SHOULDER_ROOT: tuple[float, float] = (0.805, 0.54)
"""``RingPlacement.shoulder_root`` of ``ROOT_PULL_PLACEMENT``: the weight is the least-squares
one on the 48 calibration frames of the four ``BODY_SHAPES`` (outward error of the ring line's
shoulder on the root ring's outward offset, both arms; ``benchmarks/shoulder_bulk_protocol.py
--calibrate-root``), none of them a protocol body; the level is the calibrated
``shoulder_ring``."""
ROOT_PULL_BULK: tuple[float, float, float] = (1.9, 1.39, 1.47)
"""``SHOULDER_BULK`` refit after the pull (frame 0 of every protocol cell,
``shoulder_bulk_protocol.py --fit-frame0`` with ``ROOT_PULL_PLACEMENT``)."""


OWN_ARM_PLACEMENT = RingPlacement(
    arm_girth_levels=(0.30, 0.40),
    elbow_bend_offset=(0.0, 0.0),
    shoulder_source="axis",
    knee_shift_by_girth=True,
    shoulder_bulk=SHOULDER_BULK,
)
"""A body's own surface: the upper arm's webbing judged against the arm's own forearm, bent
elbows where the forearm and upper-arm axes meet, a bent knee's shin shift in units of the
shin's own girth, and the shoulders always from the upper-arm axis (never the neck fallback,
which a visual hull's webbed armpit needs; a muscular arm's trimmed rings sent its shoulders
there 9-12 cm off), moved in and forward on a bulky upper arm (``SHOULDER_BULK``).  Held out
on clean meshes (15 bodies x 9 motions) MPJPE 1.82 (defaults) -> 1.57 cm since issue 11's
seventh round; on visual hulls and the live preview's hull worse,
hence not the default (docs/skeleton-method.md)."""


ROOT_PULL_PLACEMENT = replace(
    OWN_ARM_PLACEMENT, shoulder_root=SHOULDER_ROOT, shoulder_bulk=ROOT_PULL_BULK
)
"""``OWN_ARM_PLACEMENT`` with the shoulders pulled towards the arm's root ring (issue 11's
eighth round): better held out on clean meshes, but on the clean arm-stretch/default take its
shoulder-elbow bones slip past the steady-bone tolerance, so the final stage comes out rougher
than the initial one (docs/skeleton-method.md); not used by default."""


@dataclass(frozen=True)
class InitialParams:
    """Settings of :func:`initial_skeleton`."""

    placement: Literal["rings", "paper"] = "rings"
    segment: SegmentParams = field(default_factory=SegmentParams)
    rings: RingPlacement = field(default_factory=RingPlacement)
    correction: BodyCorrection | None = DEFAULT_BODY_CORRECTION
    """trunk joints moved by a least-squares function of the measured body
    (:mod:`stc_service.skeleton.body_fit`); None: the ring placement alone"""
    measure_body: bool = True
    """measure the body features (``FrameSkeleton.features``) even without a correction"""
    extremities: ExtremityOffsets | None = None
    """a visual hull's wrists, hands, ankles and feet moved in their limb frames
    (:mod:`stc_service.skeleton.hull_extremities`); None: at their rings"""


SURFACE_PARAMS = InitialParams(rings=OWN_ARM_PLACEMENT, correction=SURFACE_BODY_CORRECTION)
"""The initial skeleton of a mesh that is a body's own surface (an imported mesh sequence,
a scan): the arms judged against their own girth (``OWN_ARM_PLACEMENT``) and the trunk
corrected by the fit on that placement (``SURFACE_BODY_CORRECTION``, with the trunk's pitch).
The service's own reconstructions are visual hulls, which thicken every limb: they keep the
defaults."""
HULL_PARAMS = InitialParams(extremities=HULL_EXTREMITY_OFFSETS)
"""The initial skeleton of our own reconstructions, visual hulls (what ``initial_skeleton``
uses when given no settings): the defaults, with the wrists, hands, ankles and feet moved
from their rings by the offsets fitted on hulls (:mod:`stc_service.skeleton.hull_extremities`)."""


@dataclass(frozen=True)
class FrameSkeleton:
    """The initial skeleton of one frame.

    joints : (20, 3) float, world metres, NaN where a joint was not found
    confidence : (20,) float in [0, 1], 0 where not found
    labels : (V,) int, the :class:`Part` of each input vertex, -1 for dropped vertices
    graph_ok : the patch graph is the expected one (see ``EXPECTED_PATCH_EDGES``)
    problems : why the frame is flagged (empty when all checks passed)
    features : (N_FEATURES,) float, the measured body (``body_fit.FEATURE_NAMES``), NaN
        where not measured (the paper placement measures nothing)
    neck_anchored : (2,) bool, (left, right) shoulder placed from shoulder_center in the
        trunk frame (its upper-arm rings were webbed, or thick)
    """

    joints: np.ndarray
    confidence: np.ndarray
    labels: np.ndarray
    graph_ok: bool
    problems: tuple[str, ...]
    features: np.ndarray = field(default_factory=lambda: np.full(N_FEATURES, np.nan))
    neck_anchored: np.ndarray = field(default_factory=lambda: np.zeros(2, dtype=bool))


EXPECTED_PATCH_EDGES: frozenset[tuple[Part, Part]] = frozenset(
    {
        (Part.HEAD, Part.UPPER_TORSO),
        (Part.UPPER_TORSO, Part.LOWER_TORSO),
        (Part.UPPER_TORSO, Part.UPPER_ARM_L),
        (Part.UPPER_ARM_L, Part.FOREARM_L),
        (Part.FOREARM_L, Part.HAND_L),
        (Part.UPPER_TORSO, Part.UPPER_ARM_R),
        (Part.UPPER_ARM_R, Part.FOREARM_R),
        (Part.FOREARM_R, Part.HAND_R),
        (Part.LOWER_TORSO, Part.THIGH_L),
        (Part.THIGH_L, Part.SHIN_L),
        (Part.SHIN_L, Part.FOOT_L),
        (Part.LOWER_TORSO, Part.THIGH_R),
        (Part.THIGH_R, Part.SHIN_R),
        (Part.SHIN_R, Part.FOOT_R),
    }
)
"""The paper's patch graph: upper torso has the unique maximum degree (4), lower torso
the unique degree 3."""

_ARM_JOINTS = {
    Limb.ARM_L: (Joint.SHOULDER_LEFT, Joint.ELBOW_LEFT, Joint.WRIST_LEFT, Joint.HAND_LEFT),
    Limb.ARM_R: (Joint.SHOULDER_RIGHT, Joint.ELBOW_RIGHT, Joint.WRIST_RIGHT, Joint.HAND_RIGHT),
}
_LEG_JOINTS = {
    Limb.LEG_L: (Joint.HIP_LEFT, Joint.KNEE_LEFT, Joint.ANKLE_LEFT, Joint.FOOT_LEFT),
    Limb.LEG_R: (Joint.HIP_RIGHT, Joint.KNEE_RIGHT, Joint.ANKLE_RIGHT, Joint.FOOT_RIGHT),
}
_LIMB_PATCHES = {
    Limb.ARM_L: (Part.UPPER_ARM_L, Part.FOREARM_L, Part.HAND_L),
    Limb.ARM_R: (Part.UPPER_ARM_R, Part.FOREARM_R, Part.HAND_R),
    Limb.LEG_L: (Part.THIGH_L, Part.SHIN_L, Part.FOOT_L),
    Limb.LEG_R: (Part.THIGH_R, Part.SHIN_R, Part.FOOT_R),
}


def check_patch_graph(labels: np.ndarray, faces: np.ndarray) -> list[str]:
    """Compare the patch adjacency with the paper's graph; return what differs.

    labels : (N,) int, faces : (F, 3) int.  Empty list when CShoulder (unique max degree)
    is the upper torso, Waist (unique degree 3) the lower torso and the edges match.
    """
    adj = patch_adjacency(labels, faces)
    problems = []
    found = {(Part(a), Part(b)) for a, b in zip(*np.nonzero(np.triu(adj)), strict=True)}
    expected = {tuple(sorted(e)) for e in EXPECTED_PATCH_EDGES}
    extra = sorted(found - expected)
    missing = sorted(expected - found)
    if extra:
        problems.append(
            "unexpected patch contacts: "
            + ", ".join(f"{a.name.lower()}-{b.name.lower()}" for a, b in extra)
        )
    if missing:
        problems.append(
            "missing patch contacts: "
            + ", ".join(f"{a.name.lower()}-{b.name.lower()}" for a, b in missing)
        )
    degree = adj.sum(axis=1)
    top = np.flatnonzero(degree == degree.max())
    if len(top) != 1 or top[0] != Part.UPPER_TORSO:
        problems.append("CShoulder (unique max-degree patch) is not the upper torso")
    three = np.flatnonzero(degree == 3)
    if len(three) != 1 or three[0] != Part.LOWER_TORSO:
        problems.append("Waist (unique degree-3 patch) is not the lower torso")
    return problems


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-12 else np.zeros(3)


def _orthogonal(v: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Unit part of ``v`` orthogonal to unit ``axis``."""
    return _unit(v - (v @ axis) * axis)


def _ring_quality(ring: Ring | None, persistence: float, min_persistence: float) -> float:
    """Confidence of a ring joint: round rings on persistent limbs score high."""
    if ring is None:
        return 0.0
    round_score = float(np.clip((ring.elongation - 0.2) / 0.5, 0.0, 1.0))
    limb_score = float(np.clip(persistence / (2.0 * min_persistence), 0.0, 1.0))
    return round_score * limb_score


def _typical_radius(seg: Segmentation, limb: Limb, fraction: float, rp: RingPlacement) -> float:
    """Metres: a clean typical body's ring radius for ``limb`` at ``fraction``."""
    field = seg.limbs[limb]
    assert field is not None
    profile = rp.arm_radius if limb in (Limb.ARM_L, Limb.ARM_R) else rp.leg_radius
    return float(np.interp(fraction, rp.profile_levels, profile)) * field.scale


def limb_tube_ring(
    seg: Segmentation, limb: Limb, fraction: float, rp: RingPlacement, girth: float = 1.0
) -> tuple[Ring | None, bool]:
    """Ring of an arm or leg at ``fraction``, trimmed to the limb when it is webbed;
    ``girth`` : the limb's own thickness relative to the typical profile (``limb_girth``)."""
    if seg.limbs[limb] is None:
        return None, False
    expected = girth * _typical_radius(seg, limb, fraction, rp)
    return seg.tube_ring(limb, fraction, expected, rp.ring_growth, rp.ring_trim)


def limb_girth(
    seg: Segmentation, limb: Limb, levels: tuple[float, ...], rp: RingPlacement
) -> float:
    """The limb's thickness relative to the typical profile, at least 1: the smallest ratio
    of ring radius to typical radius over ``levels``.

    A heavy or muscular arm is thick all along, so its upper-arm rings pass the webbing test
    against a *typical* radius without touching the trunk; judged against its own forearm
    they do not.  The smallest ratio, because webbing (a forearm against the hip) only ever
    widens a ring; at least 1, so a slim arm keeps the typical test."""
    if seg.limbs[limb] is None or not levels:
        return 1.0
    ratios = []
    for level in levels:
        ring = seg.ring(limb, level)
        if ring is not None:
            ratios.append(ring.radius / _typical_radius(seg, limb, level, rp))
    return max(1.0, min(ratios)) if ratios else 1.0


def upper_arm_bulk(seg: Segmentation, limb: Limb, rp: RingPlacement, ratio: float) -> float:
    """Metres of the upper arm's mean raw ring radius at ``rp.bulk_levels`` beyond ``ratio``
    times the forearm's (the smallest ring radius at ``rp.arm_girth_levels``), at least 0.

    Ordinary arms measure 1.5-1.9 forearm radii there, the muscular men's 2.2-2.3."""
    upper = [seg.ring(limb, level) for level in rp.bulk_levels]
    fore = [seg.ring(limb, level) for level in rp.arm_girth_levels]
    upper_r = [r.radius for r in upper if r is not None]
    fore_r = [r.radius for r in fore if r is not None]
    if not upper_r or not fore_r:
        return 0.0
    forearm = min(fore_r)
    return max(0.0, float(np.mean(upper_r)) - ratio * forearm)


def shin_girth(seg: Segmentation, limb: Limb, rp: RingPlacement) -> float:
    """The shin's thickness relative to the typical profile: the mean radius of its rings
    at ``rp.shin_axis`` over the typical mean there (1.0 when none is found).

    Unlike ``limb_girth`` not held at 1 or above: a slim calf needs a smaller shift too."""
    radii, typical = [], []
    for level in np.linspace(rp.shin_axis[0], rp.shin_axis[1], 5):
        ring, _ = limb_tube_ring(seg, limb, float(level), rp)
        if ring is not None:
            radii.append(ring.radius)
            typical.append(_typical_radius(seg, limb, float(level), rp))
    return float(np.mean(radii) / np.mean(typical)) if radii else 1.0


def _axis_line(
    seg: Segmentation,
    limb: Limb,
    span: tuple[float, float],
    rp: RingPlacement | None = None,
    girth: float = 1.0,
) -> AxisLine | None:
    """Line through ring centroids of ``limb`` at levels in ``span``.

    Returns (point, unit direction pointing away from the extremity, number of rings that
    had to be trimmed), or None when fewer than two rings exist.
    """
    cents, radii = [], []
    n_trimmed = 0
    for f in np.linspace(span[0], span[1], 5):
        if rp is not None:
            ring, trimmed = limb_tube_ring(seg, limb, float(f), rp, girth)
            n_trimmed += int(trimmed)
        else:
            ring = seg.ring(limb, float(f))
        if ring is not None:
            cents.append(ring.centroid)
            radii.append(ring.radius)
    if len(cents) < 2:
        return None
    pts = np.asarray(cents)
    mean = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - mean)
    direction = vt[0]
    if float(direction @ (pts[-1] - pts[0])) < 0:
        direction = -direction
    return mean, direction, float(n_trimmed)


class _Placer:
    """Collects joints and confidences for one frame."""

    def __init__(self) -> None:
        self.joints = np.full((N_JOINTS, 3), np.nan)
        self.confidence = np.zeros(N_JOINTS)
        self.neck_anchored = np.zeros(2, dtype=bool)
        """(left, right): the shoulder was placed from shoulder_center in the trunk frame"""

    def put(self, joint: Joint, position: np.ndarray | None, confidence: float) -> None:
        if position is not None and np.isfinite(position).all():
            self.joints[joint] = position
            self.confidence[joint] = confidence

    def get(self, joint: Joint) -> np.ndarray | None:
        p = self.joints[joint]
        return p if np.isfinite(p).all() else None


def _anchor_offset(
    anchor: np.ndarray,
    axis: np.ndarray,
    outward: np.ndarray,
    forward: np.ndarray,
    offset: Vec3,
    scale: float,
) -> np.ndarray:
    """anchor + scale * (a * axis + b * outward + c * forward), frame made orthonormal."""
    out = _orthogonal(outward, axis)
    fwd = _orthogonal(forward - (forward @ out) * out, axis)
    return anchor + scale * (offset[0] * axis + offset[1] * out + offset[2] * fwd)


def _place_rings(seg: Segmentation, params: InitialParams) -> _Placer:
    rp, sp_ = params.rings, params.segment
    placer = _Placer()
    ring_q = {}

    def ring_joint(joint: Joint, limb: Limb, fraction: float, merge: float = 0.0) -> None:
        field = seg.limbs[limb]
        trimmed = False
        if merge > 0 or limb == Limb.HEAD:
            ring = seg.ring(limb, fraction, merge)
        else:
            ring, trimmed = limb_tube_ring(seg, limb, fraction, rp)
        persistence = 0.0 if field is None else field.persistence
        quality = _ring_quality(ring, persistence, sp_.min_extremity_persistence)
        if trimmed:
            quality *= 0.5
        ring_q[joint] = quality
        placer.put(joint, None if ring is None else ring.centroid, quality)

    for limb, (sh, el, wr, ha) in _ARM_JOINTS.items():
        ring_joint(ha, limb, rp.hand_ring, rp.merge_radius)
        ring_joint(wr, limb, rp.wrist_ring)
        ring_joint(el, limb, rp.elbow_ring)
        ring_joint(sh, limb, rp.shoulder_ring)
    for limb, (_, kn, an, fo) in _LEG_JOINTS.items():
        ring_joint(fo, limb, rp.foot_ring, rp.merge_radius)
        ring_joint(an, limb, rp.ankle_ring)
        ring_joint(kn, limb, rp.knee_ring)
    ring_joint(Joint.HEAD, Limb.HEAD, rp.head_ring)
    # the neck ring scores the joint (and stands in when the head ring is missing); the
    # joint itself moves onto the head-to-neck line
    ring_joint(Joint.SHOULDER_CENTER, Limb.HEAD, rp.neck_line[1])
    placer.put(
        Joint.SHOULDER_CENTER,
        neck_joint(seg, rp.neck_line, rp.neck_offset),
        placer.confidence[Joint.SHOULDER_CENTER],
    )

    forward = seg.forward
    for limb, (_, knee, _, _) in _LEG_JOINTS.items():
        shin, thigh = rp.knee_bend_offset
        if rp.knee_shift_by_girth:
            shin *= shin_girth(seg, limb, rp)
        _place_bent_knee(placer, seg, rp, limb, knee, offsets=(shin, thigh))
    girths = {limb: limb_girth(seg, limb, rp.arm_girth_levels, rp) for limb in _ARM_JOINTS}
    if rp.elbow_bend_offset is not None:
        for limb, (_, elbow, _, _) in _ARM_JOINTS.items():
            _place_bent_knee(
                placer,
                seg,
                rp,
                limb,
                elbow,
                (rp.forearm_axis, rp.upper_arm_axis),
                rp.elbow_bend_offset,
                girths[limb],
            )
    # hips from the thigh axis lines: the rings near the crotch are the webbed ones
    axes = {limb: _axis_line(seg, limb, rp.thigh_axis, rp) for limb in _LEG_JOINTS}
    for limb, (hip, knee, _, _) in _LEG_JOINTS.items():
        other = Limb.LEG_R if limb == Limb.LEG_L else Limb.LEG_L
        line, other_line, knee_p, leg = axes[limb], axes[other], placer.get(knee), seg.limbs[limb]
        if line is None or knee_p is None or leg is None:
            continue
        outward = line[0] - (
            other_line[0] if other_line is not None else seg.mesh.vertices[seg.centre]
        )
        pos = _anchor_offset(knee_p, line[1], outward, forward, rp.hip_offset, leg.scale)
        placer.put(hip, pos, 0.9 * ring_q[knee])
    _place_shoulders(placer, seg, rp, ring_q, girths)
    _place_trunk(placer, seg, rp)
    return placer


def _closest_point_of_lines(a: AxisLine, b: AxisLine) -> np.ndarray:
    """Midpoint of the shortest segment between two non-parallel lines, (3,) float."""
    p, u, _ = a
    q, w, _ = b
    d = p - q
    uw = float(u @ w)
    den = max(1.0 - uw * uw, 1e-9)
    s = (uw * float(w @ d) - float(u @ d)) / den
    t = (float(w @ d) - uw * float(u @ d)) / den
    return np.asarray(0.5 * ((p + s * u) + (q + t * w)))


@dataclass(frozen=True)
class BentJoint:
    """The two bone axes of a bent limb joint (a knee).

    lower / upper : axis lines of the bone on the extremity's side and of the one towards
    the trunk; bend : degrees between them (0 = straight); inside_lower / inside_upper :
    (3,) unit directions, in the bend plane and orthogonal to each line, towards the inside
    of the bend.
    """

    lower: AxisLine
    upper: AxisLine
    bend: float
    inside_lower: np.ndarray
    inside_upper: np.ndarray

    def meet(self, offsets: tuple[float, float], scale: float) -> np.ndarray:
        """Where the axes meet once each is moved ``offsets`` (limb-scale units) towards
        the inside of the bend: the joint centre, (3,) float."""
        lo, lu = self.lower, self.upper
        shifted_lower = (lo[0] + offsets[0] * scale * self.inside_lower, lo[1], lo[2])
        shifted_upper = (lu[0] + offsets[1] * scale * self.inside_upper, lu[1], lu[2])
        return _closest_point_of_lines(shifted_lower, shifted_upper)


def bent_joint(
    seg: Segmentation,
    limb: Limb,
    lower_span: tuple[float, float],
    upper_span: tuple[float, float],
    rp: RingPlacement,
    girth: float = 1.0,
) -> BentJoint | None:
    """The bone axes of ``limb`` through its rings at ``lower_span`` and ``upper_span``
    (fractions of the limb scale), or None when either has fewer than two rings."""
    lower = _axis_line(seg, limb, lower_span, rp, girth)
    upper = _axis_line(seg, limb, upper_span, rp, girth)
    if lower is None or upper is None:
        return None
    w, u = lower[1], upper[1]
    bend = float(np.degrees(np.arccos(np.clip(w @ u, -1.0, 1.0))))
    return BentJoint(lower, upper, bend, _orthogonal(u, w), _orthogonal(-w, u))


def _place_bent_knee(
    placer: _Placer,
    seg: Segmentation,
    rp: RingPlacement,
    limb: Limb,
    knee: Joint,
    spans: tuple[tuple[float, float], tuple[float, float]] | None = None,
    offsets: tuple[float, float] | None = None,
    girth: float = 1.0,
) -> None:
    """Move a bent knee towards where its shin and thigh axes meet.

    On a bent knee the shortest paths from the foot run round the inside of the bend, so
    the ring at the calibrated level slides up the thigh (3-4 cm at 90 degrees); the bone
    axes do not.  Between ``rp.bend_blend`` degrees the knee blends from the ring to the
    axes' meeting point (near-parallel axes meet nowhere useful).  ``spans`` / ``offsets``:
    the (lower, upper) axis spans and shifts (default the knee's); a bent elbow, whose ring
    slides up the upper arm the same way (2-3 cm past 45 degrees), sits where its forearm and
    upper-arm axes meet.
    """
    ring_p, field = placer.get(knee), seg.limbs[limb]
    if ring_p is None or field is None:
        return
    lower_span, upper_span = spans if spans is not None else (rp.shin_axis, rp.thigh_axis)
    axes = bent_joint(seg, limb, lower_span, upper_span, rp, girth)
    if axes is None:
        return
    lo, hi = rp.bend_blend
    weight = float(np.clip((axes.bend - lo) / (hi - lo), 0.0, 1.0))
    if weight == 0.0:
        return
    meet = axes.meet(offsets if offsets is not None else rp.knee_bend_offset, field.scale)
    if np.linalg.norm(meet - ring_p) > rp.max_bend_shift * field.scale:
        return  # the axes cross far from the ring: one of them is off, keep the ring
    placer.put(knee, (1.0 - weight) * ring_p + weight * meet, placer.confidence[knee])


def neck_joint(seg: Segmentation, levels: tuple[float, float], offset: float) -> np.ndarray | None:
    """shoulder_center on the line from the head's centre through a neck ring, (3,) float.

    The head's level-set rings tilt with the head, so a ring at a fixed level slides along
    the neck as the head nods or the trunk leans (a squat: 6 cm off); the straight line
    from the head's centre through a low neck ring follows the neck itself.
    """
    head = seg.limbs[Limb.HEAD]
    top, low = seg.ring(Limb.HEAD, levels[0]), seg.ring(Limb.HEAD, levels[1])
    if head is None or top is None or low is None:
        return None
    direction = _unit(low.centroid - top.centroid)
    return np.asarray(low.centroid + offset * head.scale * direction)


def _trunk_axes(
    placer: _Placer, seg: Segmentation
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(up, left, forward) unit vectors of the trunk from the hips and the neck ring."""
    hl, hr, neck = (
        placer.get(Joint.HIP_LEFT),
        placer.get(Joint.HIP_RIGHT),
        placer.get(Joint.SHOULDER_CENTER),
    )
    if hl is None or hr is None or neck is None:
        return None
    up = _unit(neck - 0.5 * (hl + hr))
    left = _orthogonal(hl - hr, up)
    fwd = np.cross(left, up)
    return up, left, fwd


def _place_shoulders(
    placer: _Placer,
    seg: Segmentation,
    rp: RingPlacement,
    ring_q: dict[Joint, float],
    girths: dict[Limb, float] | None = None,
) -> None:
    """Shoulders from the upper-arm axis where its rings are clean, else from the trunk.

    An upper arm fused to the trunk (arms at the sides, armpit webbing) widens its rings;
    then the shoulder comes from the neck ring and the trunk frame (calibrated offsets in
    head-scale units), which does not need the arm at all.  ``girths``: each arm's own
    thickness (``limb_girth``), which the upper arm's webbing test is judged against.
    """
    axes = _trunk_axes(placer, seg)
    head = seg.limbs[Limb.HEAD]
    bulk = 0.0
    if rp.shoulder_bulk is not None:
        # the body's, not one arm's: the smaller of the two, so that a loose sleeve or a hand
        # on one upper arm (a scan's jumper: 2.2 cm on one arm in 2 of 10 frames) moves nothing
        bulk = min(upper_arm_bulk(seg, limb, rp, rp.shoulder_bulk[0]) for limb in _ARM_JOINTS)
    for k, (limb, (sh, el, _, _)) in enumerate(_ARM_JOINTS.items()):
        side = 1.0 if limb == Limb.ARM_L else -1.0
        trunk_pos = None
        neck = placer.get(Joint.SHOULDER_CENTER)
        if axes is not None and neck is not None and head is not None:
            up, left, fwd = axes
            o = rp.shoulder_trunk_offset
            trunk_pos = neck + head.scale * (o[0] * up + side * o[1] * left + o[2] * fwd)
        arm, elbow_p = seg.limbs[limb], placer.get(el)
        girth = 1.0 if girths is None else girths.get(limb, 1.0)
        line = _axis_line(seg, limb, rp.upper_arm_axis, rp, girth) if arm is not None else None
        use_axis = rp.shoulder_source == "axis" or (
            rp.shoulder_source == "auto" and line is not None and line[2] == 0
        )
        if (
            use_axis
            and line is not None
            and elbow_p is not None
            and arm is not None
            and axes is not None
        ):
            anchor = elbow_p
            if rp.shoulder_from_line:
                # a muscular upper arm's rings sit behind its bone near the shoulder: the line
                # through them tilts, and an offset from the elbow lands further off than
                # the line itself (docs/skeleton-method.md)
                anchor = line[0] + float((elbow_p - line[0]) @ line[1]) * line[1]
            pos = _anchor_offset(
                anchor, line[1], side * axes[1], axes[2], rp.shoulder_offset, arm.scale
            )
            outward = side * axes[1]
            if rp.shoulder_root is not None:
                root, _ = limb_tube_ring(seg, limb, rp.shoulder_root[0], rp, girth)
                if root is not None:
                    pos = (
                        pos + rp.shoulder_root[1] * float((root.centroid - pos) @ outward) * outward
                    )
            if rp.shoulder_bulk is not None:
                _, inward, forward = rp.shoulder_bulk
                out_dir, fwd_dir = outward, axes[2]
                if rp.bulk_in_arm_frame:
                    out_dir, fwd_dir = arm_bulk_frame(axes[0], outward, axes[2], -line[1])
                pos = pos + bulk * (forward * fwd_dir - inward * out_dir)
            placer.put(sh, pos, 0.9 * ring_q.get(el, 0.0))
        elif trunk_pos is not None:
            base = placer.confidence[Joint.SHOULDER_CENTER]
            placer.put(sh, trunk_pos, 0.6 * base)
            placer.neck_anchored[k] = True


def arm_bulk_frame(
    up: np.ndarray, outward: np.ndarray, forward: np.ndarray, arm: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The trunk's outward and forward (3,) unit vectors carried along with the upper arm:
    turned by the smallest rotation that takes a hanging arm (-``up``) onto ``arm`` (3,) unit,
    shoulder towards elbow.  With the arm hanging they are the trunk's; held forward, the
    trunk's forward becomes the arm's up.  An arm pointing straight up has no smallest
    rotation: below 1e-6 of it the trunk's own directions are returned."""
    hanging = -up
    c = float(hanging @ arm)
    if 1.0 + c < 1e-6:
        return outward, forward
    k = np.cross(hanging, arm)

    def turn(v: np.ndarray) -> np.ndarray:
        return np.asarray(v * c + np.cross(k, v) + k * float(k @ v) / (1.0 + c))

    return turn(outward), turn(forward)


def trunk_frame(
    hip_l: np.ndarray, hip_r: np.ndarray, sh_l: np.ndarray, sh_r: np.ndarray, forward: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Trunk up (mid-hips -> mid-shoulders) and forward (orthogonal to up and to the
    hip+shoulder lateral line, on the side of ``forward``), both (3,) unit."""
    up = _unit(0.5 * (sh_l + sh_r) - 0.5 * (hip_l + hip_r))
    left = _orthogonal((hip_l - hip_r) + (sh_l - sh_r), up)
    fwd = np.cross(left, up)
    if float(fwd @ forward) < 0 and np.linalg.norm(forward) > 0:
        fwd = -fwd
    return up, fwd


def _place_trunk(placer: _Placer, seg: Segmentation, rp: RingPlacement) -> None:
    """hip_center and spine from the hips and the shoulders (or the neck ring)."""
    hl, hr = placer.get(Joint.HIP_LEFT), placer.get(Joint.HIP_RIGHT)
    sl, sr = placer.get(Joint.SHOULDER_LEFT), placer.get(Joint.SHOULDER_RIGHT)
    neck = placer.get(Joint.SHOULDER_CENTER)
    if hl is None or hr is None:
        return
    head = seg.limbs[Limb.HEAD]
    assert head is not None
    scale = head.scale
    if sl is not None and sr is not None:
        up, fwd = trunk_frame(hl, hr, sl, sr, seg.forward)
    elif neck is not None:
        up, fwd = trunk_frame(hl, hr, neck, neck, seg.forward)
    else:
        return
    conf = float(min(placer.confidence[[Joint.HIP_LEFT, Joint.HIP_RIGHT]]))
    hc = 0.5 * (hl + hr) + scale * (rp.hip_center_offset[0] * up + rp.hip_center_offset[1] * fwd)
    placer.put(Joint.HIP_CENTER, hc, conf)
    sc = neck
    if sc is None and sl is not None and sr is not None:
        sc = 0.5 * (sl + sr) + scale * (
            rp.shoulder_center_offset[0] * up + rp.shoulder_center_offset[1] * fwd
        )
        placer.put(
            Joint.SHOULDER_CENTER,
            sc,
            float(min(placer.confidence[[Joint.SHOULDER_LEFT, Joint.SHOULDER_RIGHT]])),
        )
    if sc is not None:
        spine = hc + rp.spine_fraction * (sc - hc) + scale * rp.spine_forward * fwd
        placer.put(Joint.SPINE, spine, conf)


def _area_weights(mesh: BodyMesh) -> np.ndarray:
    """Per-vertex area (a third of each incident face), (N,) float."""
    v, f = mesh.vertices, mesh.faces
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    return np.bincount(f.reshape(-1), weights=np.repeat(area / 3.0, 3), minlength=mesh.n_vertices)


def _place_paper(seg: Segmentation, graph_ok: bool) -> _Placer:
    """The paper's placement: patch centroids, CShoulder three-way split, completion."""
    placer = _Placer()
    v, labels, w = seg.mesh.vertices, seg.labels, _area_weights(seg.mesh)
    conf = 0.8 if graph_ok else 0.4

    def centroid(mask: np.ndarray) -> np.ndarray | None:
        if not mask.any() or w[mask].sum() <= 0:
            return None
        return np.asarray((w[mask] @ v[mask]) / w[mask].sum())

    cent = {part: centroid(labels == part) for part in Part}
    placer.put(Joint.HEAD, cent[Part.HEAD], conf)
    placer.put(Joint.SHOULDER_CENTER, cent[Part.UPPER_TORSO], conf)  # CShoulder
    placer.put(Joint.HIP_CENTER, cent[Part.LOWER_TORSO], conf)  # Waist
    cs, waist = cent[Part.UPPER_TORSO], cent[Part.LOWER_TORSO]
    if cs is not None and waist is not None:
        placer.put(Joint.SPINE, 0.5 * (cs + waist), 0.5 * conf)  # completion: torso needs 3
    # LShoulder / RShoulder: split the CShoulder patch in three along the arm-to-arm line
    ua_l, ua_r = cent[Part.UPPER_ARM_L], cent[Part.UPPER_ARM_R]
    torso = labels == Part.UPPER_TORSO
    if ua_l is not None and ua_r is not None and torso.any():
        axis = ua_r - ua_l
        t = ((v[torso] - ua_l) @ axis) / max(float(axis @ axis), 1e-12)
        lo, hi = float(t.min()), float(t.max())
        third = (hi - lo) / 3.0
        idx = np.flatnonzero(torso)
        left_mask = np.zeros_like(torso)
        right_mask = np.zeros_like(torso)
        left_mask[idx[t < lo + third]] = True
        right_mask[idx[t > hi - third]] = True
        placer.put(Joint.SHOULDER_LEFT, centroid(left_mask), conf)
        placer.put(Joint.SHOULDER_RIGHT, centroid(right_mask), conf)
    for limb, joints in _ARM_JOINTS.items():
        for joint, part in zip(joints[1:], _LIMB_PATCHES[limb], strict=True):
            placer.put(joint, cent[part], conf)
    for limb, joints in _LEG_JOINTS.items():
        thigh = _LIMB_PATCHES[limb][0]
        for joint, part in zip(joints[1:], _LIMB_PATCHES[limb], strict=True):
            placer.put(joint, cent[part], conf)
        # completion: a leg has three patches but four joints; add the thigh-trunk boundary
        e = seg.mesh.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
        la, lb = labels[e[:, 0]], labels[e[:, 1]]
        border = np.zeros(seg.mesh.n_vertices, dtype=bool)
        touch = ((la == thigh) & (lb == Part.LOWER_TORSO)) | (
            (lb == thigh) & (la == Part.LOWER_TORSO)
        )
        border[e[touch].reshape(-1)] = True
        placer.put(joints[0], centroid(border), 0.5 * conf)
    return placer


def initial_skeleton(
    vertices: np.ndarray,
    faces: np.ndarray,
    params: InitialParams | None = None,
    facing: tuple[float, float, float] | np.ndarray = (0.0, 1.0, 0.0),
) -> FrameSkeleton:
    """The initial 20-joint skeleton of one body mesh.

    vertices : (V, 3) float, world metres, +z up; faces : (F, 3) int.
    ``facing`` : the actor's expected forward direction (the rig's start orientation),
    used only when the body itself (toe direction) cannot tell.
    ``params`` None: ``HULL_PARAMS`` (the service's own reconstructions are visual hulls).
    Returns a :class:`FrameSkeleton`; raises :class:`MeshRejected` when the mesh is empty,
    has NaN vertices or no faces, or is not a person.
    """
    params = params or HULL_PARAMS
    cleaned = clean_mesh(vertices, faces)
    if cleaned.n_vertices < 100:
        raise MeshRejected(
            f"only {cleaned.n_vertices} vertices in the largest piece: too small for a body"
        )
    working = coarsen_mesh(cleaned, params.segment.max_graph_vertices)
    seg = segment_body(working, params.segment, np.asarray(facing, dtype=np.float64))
    graph_problems = check_patch_graph(seg.labels, working.faces)
    graph_ok = not graph_problems
    features = np.full(N_FEATURES, np.nan)
    if params.placement == "paper":
        placer = _place_paper(seg, graph_ok)
    else:
        placer = _place_rings(seg, params)
        if params.measure_body or params.correction is not None:
            features = body_features(seg, placer.joints, _thigh_radius(seg, params.rings))
        if params.correction is not None and not seg.sides_from_given_facing:
            # a frame whose sides were guessed from the rig's facing may be turned half round:
            # its body frame would push the trunk the wrong way, so it keeps the rings alone
            # neck-anchored shoulders stay put: moving them with the corrected neck was worse
            # held out (docs/skeleton-method.md)
            placer.joints = apply_correction(placer.joints, features, params.correction)
        if params.extremities is not None:
            placer.joints = correct_extremities(placer.joints, params.extremities)
        placer.joints = keep_inside(placer.joints, seg, params.rings.min_joint_depth)
    labels = np.full(working.source_index.shape[0], UNLABELLED, dtype=np.int64)
    mapped = working.source_index >= 0
    labels[mapped] = seg.labels[working.source_index[mapped]]
    missing = [
        Joint(j).name.lower() for j in range(N_JOINTS) if not np.isfinite(placer.joints[j]).all()
    ]
    problems = list(seg.problems) + graph_problems
    if missing:
        problems.append("joints not found: " + ", ".join(missing))
    confidence = placer.confidence.copy()
    if seg.head_from_central:
        # measured from a tip that may lie in the face (an open mouth): weak head and neck
        confidence[[Joint.HEAD, Joint.SHOULDER_CENTER]] *= HEAD_GUESSED_CONFIDENCE
    if seg.sides_from_given_facing:
        # left/right came from the rig's facing, not from the body: a guess that the
        # sequence's alignment should overrule from frames whose sides the body decided
        confidence[list(SIDED_JOINTS)] *= SIDES_GUESSED_CONFIDENCE
    return FrameSkeleton(
        joints=placer.joints,
        confidence=confidence,
        labels=labels,
        graph_ok=graph_ok,
        problems=tuple(problems),
        features=features,
        neck_anchored=placer.neck_anchored.copy(),
    )


INSIDE_JOINTS = tuple(
    j
    for j in Joint
    if j not in (Joint.HAND_LEFT, Joint.HAND_RIGHT, Joint.FOOT_LEFT, Joint.FOOT_RIGHT)
)
"""joints kept under the surface (hands and feet sit close to it by nature)"""
DEPTH_NEIGHBOURS = 8


def keep_inside(joints: np.ndarray, seg: Segmentation, min_depth: float) -> np.ndarray:
    """joints : (20, 3) -> (20, 3) with every ``INSIDE_JOINTS`` joint at least ``min_depth``
    under the surface.

    Depth is the mean, over the nearest ``DEPTH_NEIGHBOURS`` vertices, of the joint's
    distance behind each vertex's tangent plane; a shallower joint moves along the mean
    inward normal.  Offsets calibrated on clean bodies can land a shoulder or the head just
    outside a real person's surface (loose clothing, a small head); inside is where a joint
    is.  A joint farther than ``min_depth`` from every vertex and inside by the generalised
    winding number stays put whatever the tangent planes say (skin folded into the body)."""
    from scipy.spatial import cKDTree

    out = joints.copy()
    rows = [int(j) for j in INSIDE_JOINTS if np.isfinite(joints[j]).all()]
    if not rows or min_depth <= 0:
        return out
    vertices, normals = seg.mesh.vertices, seg.normals
    gaps, nearest = cKDTree(vertices).query(joints[rows], k=DEPTH_NEIGHBOURS)
    for joint, near, gap in zip(rows, nearest, gaps[:, 0], strict=True):
        n = normals[near]
        depth = float(np.mean(np.einsum("ki,ki->k", vertices[near] - joints[joint], n)))
        if depth >= min_depth:
            continue
        if gap > min_depth and abs(winding_number(joints[joint], vertices, seg.mesh.faces)) > 0.5:
            # farther than min_depth from every vertex and inside: the nearest skin is
            # folded into the body (a heavy thigh raised against the belly) and its normals
            # point the wrong way; pushed along them the hip_center went 5-7 cm off
            continue
        inward = -_unit(n.mean(axis=0))
        out[joint] = joints[joint] + (min_depth - depth) * inward
    return out


THIGH_RADIUS_LEVEL = 0.8
"""leg-scale fraction of the thigh ring whose radius measures the thigh (in the thigh axis)"""


def _thigh_radius(seg: Segmentation, rp: RingPlacement) -> float:
    """Mean radius (m) of the two thighs' (trimmed) rings, NaN when either is missing."""
    radii = []
    for limb in (Limb.LEG_L, Limb.LEG_R):
        ring, _ = limb_tube_ring(seg, limb, THIGH_RADIUS_LEVEL, rp)
        radii.append(np.nan if ring is None else ring.radius)
    return float(np.mean(radii))
