"""Trunk joints that follow the body: a least-squares correction on measured body features.

The ring placement puts hips, shoulders and trunk joints at offsets calibrated on a few
bodies; on a wide-hipped, heavy or muscular body those offsets are off by centimetres, and the
error is systematic (the same every frame).  This module measures the body in front of the
cameras on the frame's own mesh and moves the trunk joints by a linear function of those
measurements, in the body frame:

* body frame (from the placed joints): x from the right hip to the left hip, z up (mid-hips to
  shoulder_center), y forward (x cross z), made orthonormal;
* features (metres, plus a constant 1, ``FEATURE_NAMES``): the leg and head scales; the
  pelvis' width, depth and the middle of its depth (every vertex but the arms' within a slab at
  the hips' height, 5-95 % extents in the body frame: the thighs' tops count, as they do in a
  hip width); the chest's (the upper-torso patch halfway between spine and shoulders); the
  thigh's ring radius; the placed hips' separation; where the crotch (the middle of the
  shortest foot-to-foot geodesic) lies forward of and below the placed hips;
* correction: ``joint += frame @ (coefficients[j] @ features)`` for hip_center, spine,
  shoulder_center, the head and both hips (left and right share one fit, mirrored in x).

The coefficients are fitted by ``benchmarks/bench_skeleton.py --protocol`` on the protocol
bodies and motions (``benchmarks/skeleton_protocol.py``); every figure the docs quote comes
from fits that left out the scored cell's shape and motion.  The shoulders are not corrected
(held out they got worse: they move with the arms).  Pure functions on arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stc_service.skeleton.joints import Joint
from stc_service.skeleton.segment import Limb, Part, Segmentation

FEATURE_NAMES: tuple[str, ...] = (
    "one",
    "leg_scale",
    "head_scale",
    "pelvis_width",
    "pelvis_depth",
    "chest_width",
    "chest_depth",
    "thigh_radius",
    "hip_separation",
    "crotch_y",
    "crotch_z",
    "pelvis_centre_y",
    "chest_centre_y",
)
N_FEATURES = len(FEATURE_NAMES)

CORRECTED_JOINTS: tuple[Joint, ...] = (
    Joint.HIP_CENTER,
    Joint.SPINE,
    Joint.SHOULDER_CENTER,
    Joint.HEAD,
    Joint.HIP_LEFT,
    Joint.HIP_RIGHT,
)
"""The shoulders are left out: they move with the arms, and a body-frame correction made them
worse held out (3.6 -> 3.8 cm, docs/skeleton-method.md)."""
MIRRORED: dict[Joint, Joint] = {Joint.HIP_RIGHT: Joint.HIP_LEFT}
"""Right-side joints that use their left counterpart's fit with x mirrored."""
FITTED_JOINTS: tuple[Joint, ...] = tuple(j for j in CORRECTED_JOINTS if j not in MIRRORED)

_ARM_PARTS = [
    Part.UPPER_ARM_L,
    Part.FOREARM_L,
    Part.HAND_L,
    Part.UPPER_ARM_R,
    Part.FOREARM_R,
    Part.HAND_R,
]
SLAB_HALF_HEIGHT = 0.04
"""metres: half the height of the trunk slabs the cross-sections are measured in"""


def body_frame(joints: np.ndarray) -> np.ndarray | None:
    """frame : (3, 3) float, columns x (right hip -> left hip), y (forward), z (up), from
    joints (20, 3); None when the hips or shoulder_center are missing."""
    hl, hr, sc = joints[Joint.HIP_LEFT], joints[Joint.HIP_RIGHT], joints[Joint.SHOULDER_CENTER]
    if not (np.isfinite(hl).all() and np.isfinite(hr).all() and np.isfinite(sc).all()):
        return None
    up = sc - 0.5 * (hl + hr)
    up = up / max(float(np.linalg.norm(up)), 1e-9)
    x = (hl - hr) - float((hl - hr) @ up) * up
    x = x / max(float(np.linalg.norm(x)), 1e-9)
    return np.stack([x, np.cross(x, up), up], axis=1)


def _extent(values: np.ndarray) -> float:
    if len(values) < 8:
        return float("nan")
    low, high = np.percentile(values, [5.0, 95.0])
    return float(high - low)


def _slab_extents(
    points: np.ndarray, centre: np.ndarray, frame: np.ndarray
) -> tuple[float, float, float]:
    """(width along x, depth along y, middle of the depth minus the centre's y) of ``points``
    (P, 3) within the slab at ``centre``."""
    local = (points - centre) @ frame
    inside = np.abs(local[:, 2]) < SLAB_HALF_HEIGHT
    if inside.sum() < 8:
        return float("nan"), float("nan"), float("nan")
    low, high = np.percentile(local[inside, 1], [5.0, 95.0])
    return _extent(local[inside, 0]), float(high - low), float(0.5 * (low + high))


CROTCH_BAND_M = 0.01
"""metres: vertices this close to the shortest foot-to-foot path length are on that path"""


def crotch_point(seg: Segmentation) -> np.ndarray | None:
    """(3,) the crotch: on the shortest foot-to-foot geodesic (the vertices whose two foot
    distances add up to within CROTCH_BAND_M of the least sum), where both are equal."""
    left, right = seg.limbs[Limb.LEG_L], seg.limbs[Limb.LEG_R]
    if left is None or right is None:
        return None
    total = left.distance + right.distance
    finite = np.isfinite(total)
    if not finite.any():
        return None
    on_path = finite & (total < total[finite].min() + CROTCH_BAND_M)
    candidates = np.flatnonzero(on_path)
    balance = np.abs(left.distance[candidates] - right.distance[candidates])
    return np.asarray(seg.mesh.vertices[candidates[int(np.argmin(balance))]])


def body_features(seg: Segmentation, joints: np.ndarray, thigh_radius: float) -> np.ndarray:
    """features : (N_FEATURES,) float (see ``FEATURE_NAMES``), NaN where not measurable.

    joints : (20, 3) float, the frame's placed (uncorrected) joints.
    """
    out = np.full(N_FEATURES, np.nan)
    out[0] = 1.0
    leg = [seg.limbs[limb] for limb in (Limb.LEG_L, Limb.LEG_R)]
    head = seg.limbs[Limb.HEAD]
    if leg[0] is not None and leg[1] is not None:
        out[1] = 0.5 * (leg[0].scale + leg[1].scale)
    if head is not None:
        out[2] = head.scale
    frame = body_frame(joints)
    if frame is None:
        return out
    vertices, labels = seg.mesh.vertices, seg.labels
    hl, hr = joints[Joint.HIP_LEFT], joints[Joint.HIP_RIGHT]
    hip_mid = 0.5 * (hl + hr)
    # the hands often hang at the hips' height: the pelvis is the slab without the arms
    # (the thighs' tops are in it, as they are in a pelvis' width)
    out[3], out[4], out[11] = _slab_extents(vertices[~np.isin(labels, _ARM_PARTS)], hip_mid, frame)
    sc, sp = joints[Joint.SHOULDER_CENTER], joints[Joint.SPINE]
    chest = 0.5 * (sc + sp) if np.isfinite(sp).all() else 0.5 * (sc + hip_mid)
    out[5], out[6], out[12] = _slab_extents(vertices[labels == Part.UPPER_TORSO], chest, frame)
    out[7] = thigh_radius
    out[8] = float(np.linalg.norm(hl - hr))
    crotch = crotch_point(seg)
    if crotch is not None:
        out[9], out[10] = ((crotch - hip_mid) @ frame)[1:]
    return out


@dataclass(frozen=True)
class BodyCorrection:
    """coefficients : (len(FITTED_JOINTS), 3, N_FEATURES) float, metres of body-frame offset
    per unit of each feature."""

    coefficients: tuple[tuple[tuple[float, ...], ...], ...]

    def matrix(self) -> np.ndarray:
        return np.asarray(self.coefficients, dtype=np.float64)


def correction_offsets(features: np.ndarray, correction: BodyCorrection) -> np.ndarray:
    """offsets : (len(CORRECTED_JOINTS), 3) float, body-frame metres (x right->left hip)."""
    fitted = correction.matrix() @ features  # (len(FITTED_JOINTS), 3)
    by_joint = {j: fitted[k] for k, j in enumerate(FITTED_JOINTS)}
    mirror = np.array([-1.0, 1.0, 1.0])
    return np.array(
        [by_joint[MIRRORED[j]] * mirror if j in MIRRORED else by_joint[j] for j in CORRECTED_JOINTS]
    )


NECK_ANCHORED_SHOULDERS: tuple[Joint, Joint] = (Joint.SHOULDER_LEFT, Joint.SHOULDER_RIGHT)


def apply_correction(
    joints: np.ndarray,
    features: np.ndarray,
    correction: BodyCorrection,
    neck_anchored: np.ndarray | None = None,
) -> np.ndarray:
    """joints : (20, 3) float, placed -> (20, 3) with the trunk joints moved; unchanged when a
    feature or the body frame is missing.

    neck_anchored : (2,) bool, (left, right) shoulder placed at an offset from
    shoulder_center (``FrameSkeleton.neck_anchored``) moves with shoulder_center (the offset
    it was placed at is from the neck).  Measured worse held out (shoulders 3.65 -> 3.92 cm:
    the neck's correction is least reliable on the very bodies whose shoulders are
    neck-anchored), so the product passes None."""
    frame = body_frame(joints)
    if frame is None or not np.isfinite(features).all():
        return joints
    out = joints.copy()
    offsets = correction_offsets(features, correction)
    for k, joint in enumerate(CORRECTED_JOINTS):
        if np.isfinite(out[joint]).all():
            out[joint] = out[joint] + frame @ offsets[k]
    if neck_anchored is not None:
        moved = out[Joint.SHOULDER_CENTER] - joints[Joint.SHOULDER_CENTER]
        for anchored, shoulder in zip(neck_anchored, NECK_ANCHORED_SHOULDERS, strict=True):
            if anchored and np.isfinite(moved).all():
                out[shoulder] = out[shoulder] + moved
    return out


def fit_correction(
    joints: np.ndarray, features: np.ndarray, truth: np.ndarray, ridge: float = 1e-4
) -> BodyCorrection:
    """Least squares of the body-frame errors on the features.

    joints : (N, 20, 3) placed, features : (N, N_FEATURES), truth : (N, 20, 3); frames with a
    missing feature, frame or joint are skipped.  ``ridge`` (relative to the mean square of
    each feature) keeps collinear features (scales that grow together) from cancelling.
    """
    rows: dict[Joint, tuple[list[np.ndarray], list[np.ndarray]]] = {
        j: ([], []) for j in FITTED_JOINTS
    }
    mirror = np.array([-1.0, 1.0, 1.0])
    for placed, feats, true in zip(joints, features, truth, strict=True):
        frame = body_frame(placed)
        if frame is None or not np.isfinite(feats).all():
            continue
        for joint in CORRECTED_JOINTS:
            if not np.isfinite(placed[joint]).all():
                continue
            error = frame.T @ (true[joint] - placed[joint])
            target = MIRRORED.get(joint, joint)
            rows[target][0].append(feats)
            rows[target][1].append(error * mirror if joint in MIRRORED else error)
    coefficients = []
    for joint in FITTED_JOINTS:
        x, y = np.array(rows[joint][0]), np.array(rows[joint][1])
        if len(x) < 2 * N_FEATURES:
            coefficients.append(np.zeros((3, N_FEATURES)))
            continue
        penalty = ridge * np.diag(np.mean(x * x, axis=0)) * len(x)
        penalty[0, 0] = 0.0  # the constant term is not shrunk
        solution = np.linalg.solve(x.T @ x + penalty, x.T @ y)  # (N_FEATURES, 3)
        coefficients.append(solution.T)
    return BodyCorrection(
        tuple(tuple(tuple(round(float(v), 5) for v in row) for row in c) for c in coefficients)
    )


def sequence_features(features: np.ndarray) -> np.ndarray:
    """One body per sequence: the median of each feature over the frames that measured it.

    features : (T, N_FEATURES) float, NaN where not measured -> (N_FEATURES,) float."""
    measured = np.isfinite(features).all(axis=1)
    if not measured.any():
        return np.full(features.shape[1], np.nan)
    return np.asarray(np.median(features[measured], axis=0))


def correct_sequence(
    joints: np.ndarray,
    features: np.ndarray,
    correction: BodyCorrection,
    neck_anchored: np.ndarray | None = None,
) -> np.ndarray:
    """The second pass: every frame's trunk joints moved with the sequence's own body.

    joints : (T, 20, 3) placed (uncorrected), features : (T, N_FEATURES) per frame,
    neck_anchored : (T, 2) bool or None -> (T, 20, 3); each frame keeps its own body frame,
    the features are the sequence's median (``sequence_features``), so a frame whose
    cross-section caught a hand or a fold is corrected like its neighbours."""
    body = sequence_features(features)
    anchored = np.zeros((len(joints), 2), dtype=bool) if neck_anchored is None else neck_anchored
    return np.array(
        [apply_correction(f, body, correction, a) for f, a in zip(joints, anchored, strict=True)]
    )


DEFAULT_BODY_CORRECTION = BodyCorrection(
    (
        (
            (
                0.00667,
                0.04634,
                -0.02702,
                -0.04382,
                0.00968,
                -0.03876,
                0.04048,
                0.06245,
                0.07203,
                0.00138,
                0.01348,
                -0.03238,
                -0.00226,
            ),
            (
                0.01695,
                -0.08782,
                -0.0048,
                0.09538,
                -0.41033,
                0.10658,
                0.13289,
                0.25806,
                0.14013,
                0.0212,
                -0.17879,
                0.77251,
                -0.06786,
            ),
            (
                0.02211,
                -0.09588,
                0.03803,
                0.23724,
                -0.0336,
                0.00551,
                -0.0685,
                -0.20867,
                0.08198,
                0.02426,
                0.70557,
                -0.11976,
                -0.06445,
            ),
        ),
        (
            (
                -0.00101,
                0.05872,
                -0.03692,
                -0.01594,
                0.01016,
                -0.07549,
                0.0862,
                0.10334,
                0.07395,
                -0.03996,
                0.04569,
                -0.00905,
                0.14201,
            ),
            (
                -0.02725,
                -0.15325,
                0.03569,
                0.07206,
                -0.25233,
                -0.11628,
                0.34261,
                0.03039,
                0.20627,
                -0.04188,
                -0.18075,
                0.5041,
                0.56255,
            ),
            (
                0.03718,
                0.03361,
                -0.03117,
                0.02392,
                -0.19056,
                0.2501,
                -0.16792,
                0.33221,
                0.07471,
                -0.21677,
                0.56755,
                0.20951,
                -0.07453,
            ),
        ),
        (
            (
                -0.00419,
                0.03848,
                -0.01484,
                0.00774,
                0.02322,
                -0.08099,
                0.03807,
                0.04436,
                -0.01413,
                0.00922,
                -0.05746,
                -0.04947,
                0.02253,
            ),
            (
                0.04016,
                -0.07981,
                0.0265,
                -0.00971,
                0.03371,
                0.20969,
                -0.23866,
                0.06645,
                -0.19164,
                0.13416,
                0.05082,
                -0.10207,
                0.20717,
            ),
            (
                -0.03189,
                -0.03381,
                0.04666,
                -0.1176,
                -0.23217,
                0.30758,
                -0.2278,
                0.12817,
                0.09015,
                -0.28898,
                0.08732,
                0.47762,
                -0.05116,
            ),
        ),
        (
            (
                -0.02226,
                -0.04029,
                0.02502,
                0.11059,
                -0.04254,
                -0.14117,
                0.11862,
                0.01142,
                0.01397,
                -0.02253,
                0.01044,
                0.05551,
                -0.00067,
            ),
            (
                0.05653,
                0.04081,
                -0.03351,
                -0.17266,
                -0.02795,
                0.35176,
                -0.42998,
                0.39139,
                -0.18933,
                -0.22012,
                -0.06343,
                0.18799,
                0.36792,
            ),
            (
                -0.03059,
                0.18562,
                -0.08322,
                0.00827,
                -0.15518,
                -0.29934,
                0.50469,
                0.0929,
                0.14075,
                -0.1186,
                0.03297,
                0.16423,
                -0.42103,
            ),
        ),
        (
            (
                -0.00529,
                0.0744,
                0.01651,
                0.0294,
                -0.02734,
                0.07241,
                -0.00834,
                -0.17089,
                -0.46403,
                -0.00061,
                0.05266,
                0.01906,
                -0.0186,
            ),
            (
                0.01009,
                -0.08419,
                -0.00769,
                0.14247,
                -0.37465,
                0.07972,
                0.13136,
                0.08265,
                0.15643,
                0.07913,
                -0.17115,
                0.7278,
                -0.01444,
            ),
            (
                0.03045,
                -0.14352,
                0.08429,
                0.13088,
                0.04142,
                -0.07525,
                -0.12622,
                0.2053,
                -0.04688,
                0.03135,
                0.73132,
                -0.21917,
                -0.05705,
            ),
        ),
    )
)
"""Fitted on every cell of the protocol (15 MakeHuman bodies x 9 motions, 5 frames each at
30 fps: ``benchmarks/bench_skeleton.py --protocol --fit-all``); the figures quoted for it are
leave-one-shape-out and leave-one-motion-out refits of the same least squares.  The acceptance
tests' four ``BODY_SHAPES`` are not among the fitted bodies."""
