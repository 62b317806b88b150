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
                0.0018,
                0.03891,
                -0.02296,
                -0.02227,
                0.01197,
                -0.03966,
                0.04534,
                0.06949,
                0.05957,
                -0.03291,
                0.03155,
                -0.03474,
                0.01258,
            ),
            (
                0.01976,
                -0.05837,
                -0.01199,
                0.08569,
                -0.48648,
                0.05088,
                0.12238,
                0.48644,
                0.16332,
                0.04638,
                -0.1702,
                0.87588,
                -0.15073,
            ),
            (
                0.01863,
                -0.1011,
                0.03659,
                0.24015,
                -0.00664,
                0.02259,
                -0.04756,
                -0.30265,
                0.09058,
                0.01278,
                0.70747,
                -0.16148,
                -0.03445,
            ),
        ),
        (
            (
                -0.00183,
                0.05399,
                -0.03269,
                -0.01702,
                0.01086,
                -0.08611,
                0.09018,
                0.12621,
                0.06351,
                -0.04109,
                0.04986,
                -0.0033,
                0.15135,
            ),
            (
                -0.01626,
                -0.11467,
                0.00872,
                0.06367,
                -0.22761,
                -0.03831,
                0.28904,
                0.08206,
                0.2111,
                -0.06758,
                -0.06583,
                0.40978,
                0.51685,
            ),
            (
                0.03957,
                0.03884,
                -0.03279,
                0.01752,
                -0.18238,
                0.2363,
                -0.16365,
                0.32978,
                0.07358,
                -0.20397,
                0.57097,
                0.1924,
                -0.07609,
            ),
        ),
        (
            (
                -0.00074,
                0.03603,
                -0.01583,
                0.00293,
                0.02486,
                -0.07675,
                0.04146,
                0.04759,
                -0.0154,
                0.01399,
                -0.05752,
                -0.05272,
                0.02113,
            ),
            (
                0.02954,
                -0.05628,
                0.01792,
                0.01522,
                0.01959,
                0.16831,
                -0.19845,
                0.04046,
                -0.16072,
                0.1336,
                0.05583,
                -0.0946,
                0.17029,
            ),
            (
                -0.03558,
                -0.03208,
                0.04865,
                -0.10155,
                -0.25177,
                0.29883,
                -0.24388,
                0.15198,
                0.09596,
                -0.29691,
                0.08434,
                0.50882,
                -0.0434,
            ),
        ),
        (
            (
                -0.02195,
                -0.04192,
                0.02584,
                0.11356,
                -0.04233,
                -0.14679,
                0.12577,
                0.01626,
                0.00807,
                -0.02552,
                0.01125,
                0.05576,
                -0.0051,
            ),
            (
                0.05568,
                0.03229,
                -0.02725,
                -0.16846,
                -0.02359,
                0.37447,
                -0.47057,
                0.37639,
                -0.2025,
                -0.22741,
                -0.05778,
                0.18845,
                0.40238,
            ),
            (
                -0.03328,
                0.18812,
                -0.08183,
                0.01258,
                -0.15785,
                -0.30243,
                0.49963,
                0.08266,
                0.14164,
                -0.11942,
                0.03899,
                0.16608,
                -0.42111,
            ),
        ),
        (
            (
                -0.00654,
                0.07401,
                0.0151,
                0.02905,
                -0.02718,
                0.08716,
                -0.00139,
                -0.23136,
                -0.45696,
                0.00783,
                0.04215,
                0.02293,
                -0.0157,
            ),
            (
                0.01035,
                -0.08069,
                -0.0082,
                0.12738,
                -0.38855,
                0.06819,
                0.12004,
                0.17727,
                0.18123,
                0.08178,
                -0.15772,
                0.74188,
                -0.02062,
            ),
            (
                0.03004,
                -0.14196,
                0.08363,
                0.12051,
                0.02843,
                -0.08306,
                -0.12505,
                0.26318,
                -0.02533,
                0.02854,
                0.73787,
                -0.20114,
                -0.06193,
            ),
        ),
    )
)
"""Fitted on every cell of the protocol (15 MakeHuman bodies x 9 motions, 5 frames each at
30 fps: ``benchmarks/bench_skeleton.py --protocol --fit-all``); the figures quoted for it are
leave-one-shape-out and leave-one-motion-out refits of the same least squares.  The acceptance
tests' four ``BODY_SHAPES`` are not among the fitted bodies."""
