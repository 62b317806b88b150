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
  and one feature of the pose, not the body: the trunk's pitch (the world height of the body
  frame's forward axis), which only the neck and the head use (``POSE_JOINTS``);
* correction: ``joint += frame @ (coefficients[j] @ features)`` for hip_center, spine,
  shoulder_center, the head and both hips (left and right share one fit, mirrored in x), with
  the features held inside the range of the bodies it was fitted on.

The coefficients are fitted by ``benchmarks/bench_skeleton.py --protocol`` on the protocol
bodies and motions (``benchmarks/skeleton_protocol.py``), Huber-reweighted so that one body
unlike the others does not set everyone's correction; every figure the docs quote comes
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
    "trunk_pitch",
)
N_FEATURES = len(FEATURE_NAMES)
POSE_FEATURES: tuple[int, ...] = (FEATURE_NAMES.index("trunk_pitch"),)
"""Features of the frame's pose, not of the body: a sequence's second pass
(``correct_sequence``) takes the body's features as medians over the take and these per frame"""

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
POSE_JOINTS: tuple[Joint, ...] = (Joint.SHOULDER_CENTER, Joint.HEAD)
"""The joints whose correction uses ``POSE_FEATURES`` (the others' coefficients there are 0):
the neck and the head sit ahead of or behind the trunk's line as it pitches (a squat's lean,
a kick's lean back); the hips' and the lower trunk's errors did not follow the pitch (held out
on the protocol: hips 2.04 / 1.91 -> 2.20 / 2.09 cm with it, docs/skeleton-method.md)"""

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


def trunk_pitch(joints: np.ndarray) -> float:
    """The world z (+z up) of the body frame's forward axis (``body_frame``) of joints
    (20, 3): 0 upright, negative leaning forward; NaN without a body frame."""
    frame = body_frame(joints)
    return float("nan") if frame is None else float(frame[2, 1])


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
    out[POSE_FEATURES[0]] = trunk_pitch(joints)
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
    per unit of each feature.

    feature_range : ((N_FEATURES,), (N_FEATURES,)) float, the least and greatest value of each
    feature over the frames it was fitted on, or None (no limit).  A body outside that range
    (heavier, more muscular than any fitted one) is corrected as the nearest fitted body would
    be: a linear fit is not trusted beyond its data."""

    coefficients: tuple[tuple[tuple[float, ...], ...], ...]
    feature_range: tuple[tuple[float, ...], tuple[float, ...]] | None = None

    def matrix(self) -> np.ndarray:
        return np.asarray(self.coefficients, dtype=np.float64)

    def clip(self, features: np.ndarray) -> np.ndarray:
        """features : (N_FEATURES,) -> (N_FEATURES,) within ``feature_range``."""
        if self.feature_range is None:
            return features
        low, high = (np.asarray(r, dtype=np.float64) for r in self.feature_range)
        return np.asarray(np.clip(features, low, high))


def correction_offsets(features: np.ndarray, correction: BodyCorrection) -> np.ndarray:
    """offsets : (len(CORRECTED_JOINTS), 3) float, body-frame metres (x right->left hip)."""
    fitted = correction.matrix() @ correction.clip(features)  # (len(FITTED_JOINTS), 3)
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


HUBER_K = 1.345
"""Huber's tuning constant, in robust standard deviations of the residuals (the textbook value:
95 % of least squares' efficiency on normal errors; chosen, not fitted)"""
ROBUST_ITERATIONS = 10
MIN_RESIDUAL_SCALE_M = 1e-6
"""metres: below this residual scale every frame keeps full weight (an exact fit)"""


def fit_correction(
    joints: np.ndarray,
    features: np.ndarray,
    truth: np.ndarray,
    ridge: float = 1e-4,
    huber: float | None = HUBER_K,
    pose_joints: tuple[Joint, ...] = POSE_JOINTS,
) -> BodyCorrection:
    """Least squares of the body-frame errors on the features, made robust.

    joints : (N, 20, 3) placed, features : (N, N_FEATURES), truth : (N, 20, 3); frames with a
    missing feature, frame or joint are skipped.  ``ridge`` (relative to the mean square of
    each feature) keeps collinear features (scales that grow together) from cancelling.
    ``huber``: iteratively reweighted, each frame's weight min(1, huber * s / |residual|)
    with s the residuals' robust scale (1.4826 x their median length), so one body unlike
    the others (a muscular heavy man whose joints sit 5 cm off) does not pull the fit for
    every other body; None: plain least squares.  The fitted frames' feature range bounds
    the correction (``BodyCorrection.feature_range``).  ``pose_joints``: the joints fitted on
    the pose features too (() : none, as before issue 11's seventh round).
    """
    rows: dict[Joint, tuple[list[np.ndarray], list[np.ndarray]]] = {
        j: ([], []) for j in FITTED_JOINTS
    }
    used: list[np.ndarray] = []
    mirror = np.array([-1.0, 1.0, 1.0])
    for placed, feats, true in zip(joints, features, truth, strict=True):
        frame = body_frame(placed)
        if frame is None or not np.isfinite(feats).all():
            continue
        used.append(feats)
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
        columns = joint_features(joint, pose_joints)
        fitted = np.zeros((3, N_FEATURES))
        if len(x) >= 2 * len(columns):
            fitted[:, columns] = _robust_solve(x[:, columns], y, ridge, huber).T
        coefficients.append(fitted)
    feature_range = None
    if used:
        measured = np.array(used)
        feature_range = (
            tuple(round(float(v), 5) for v in measured.min(axis=0)),
            tuple(round(float(v), 5) for v in measured.max(axis=0)),
        )
    return BodyCorrection(
        tuple(tuple(tuple(round(float(v), 5) for v in row) for row in c) for c in coefficients),
        feature_range,
    )


def joint_features(joint: Joint, pose_joints: tuple[Joint, ...] = POSE_JOINTS) -> list[int]:
    """The feature indices the correction of ``joint`` (a ``FITTED_JOINTS`` entry) uses."""
    return [k for k in range(N_FEATURES) if joint in pose_joints or k not in POSE_FEATURES]


def _robust_solve(x: np.ndarray, y: np.ndarray, ridge: float, huber: float | None) -> np.ndarray:
    """x : (N, F), y : (N, 3) -> (F, 3): ridge least squares, Huber-reweighted per row."""
    penalty = ridge * np.diag(np.mean(x * x, axis=0)) * len(x)
    penalty[0, 0] = 0.0  # the constant term is not shrunk
    weights = np.ones(len(x))
    solution = np.linalg.solve(x.T @ x + penalty, x.T @ y)
    for _ in range(ROBUST_ITERATIONS if huber is not None else 0):
        assert huber is not None
        residual = np.linalg.norm(y - x @ solution, axis=1)
        scale = max(1.4826 * float(np.median(residual)), MIN_RESIDUAL_SCALE_M)
        weights = np.minimum(1.0, huber * scale / np.maximum(residual, 1e-12))
        weighted = x * weights[:, None]
        solution = np.linalg.solve(weighted.T @ x + penalty * weights.mean(), weighted.T @ y)
    return np.asarray(solution)


def sequence_features(features: np.ndarray) -> np.ndarray:
    """One body per sequence: the median of each feature over the frames that measured it.

    features : (T, N_FEATURES) float, NaN where not measured -> (N_FEATURES,) float (the pose
    features too: ``correct_sequence`` puts each frame's own back)."""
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
    cross-section caught a hand or a fold is corrected like its neighbours; the pose features
    (``POSE_FEATURES``) stay each frame's own."""
    body = sequence_features(features)
    anchored = np.zeros((len(joints), 2), dtype=bool) if neck_anchored is None else neck_anchored
    out = []
    for placed, own, a in zip(joints, features, anchored, strict=True):
        frame_features = body.copy()
        frame_features[list(POSE_FEATURES)] = own[list(POSE_FEATURES)]
        out.append(apply_correction(placed, frame_features, correction, a))
    return np.array(out)


DEFAULT_BODY_CORRECTION = BodyCorrection(
    (
        (
            (
                0.00349,
                0.03578,
                -0.02023,
                -0.02371,
                0.01454,
                -0.04171,
                0.04941,
                0.05583,
                0.04512,
                -0.0171,
                0.03917,
                -0.04028,
                0.01186,
                0.0,
            ),
            (
                0.01512,
                -0.06899,
                -0.01163,
                0.09158,
                -0.46596,
                0.09584,
                0.10913,
                0.40641,
                0.17822,
                0.0217,
                -0.17431,
                0.85399,
                -0.11657,
                0.0,
            ),
            (
                0.02255,
                -0.08964,
                0.03172,
                0.23415,
                -0.01721,
                0.0131,
                -0.05112,
                -0.27287,
                0.08907,
                0.01699,
                0.70705,
                -0.14868,
                -0.04096,
                0.0,
            ),
        ),
        (
            (
                -0.00309,
                0.04619,
                -0.02763,
                -0.0138,
                0.01179,
                -0.08975,
                0.09458,
                0.13157,
                0.0531,
                -0.04903,
                0.05298,
                -0.00091,
                0.1575,
                0.0,
            ),
            (
                -0.01893,
                -0.11423,
                0.00862,
                0.05883,
                -0.22675,
                -0.03385,
                0.28642,
                0.07552,
                0.21999,
                -0.06882,
                -0.08113,
                0.4117,
                0.52468,
                0.0,
            ),
            (
                0.03633,
                0.0372,
                -0.03172,
                0.01246,
                -0.18612,
                0.24461,
                -0.16915,
                0.31914,
                0.08884,
                -0.20755,
                0.55373,
                0.20398,
                -0.07771,
                0.0,
            ),
        ),
        (
            (
                -0.00047,
                0.03737,
                -0.01702,
                0.00357,
                0.02638,
                -0.07602,
                0.04258,
                0.04246,
                -0.01541,
                0.01475,
                -0.05725,
                -0.05578,
                0.02295,
                0.0,
            ),
            (
                0.02943,
                -0.03987,
                0.00534,
                0.01522,
                0.00623,
                0.1114,
                -0.09565,
                0.08438,
                -0.13514,
                0.13912,
                0.04984,
                -0.08998,
                0.08646,
                0.0,
            ),
            (
                -0.03358,
                -0.00573,
                0.02875,
                -0.10056,
                -0.2438,
                0.27211,
                -0.17058,
                0.11321,
                0.12311,
                -0.28244,
                0.08618,
                0.47471,
                -0.09504,
                0.0,
            ),
        ),
        (
            (
                -0.01344,
                -0.02428,
                0.00946,
                0.10893,
                -0.0113,
                -0.12708,
                0.12287,
                -0.06287,
                0.00726,
                -0.00392,
                0.0119,
                -0.00083,
                0.01691,
                0.0,
            ),
            (
                0.04964,
                0.11306,
                -0.07907,
                -0.15156,
                -0.07154,
                0.20237,
                -0.14751,
                0.43256,
                -0.08949,
                -0.21456,
                -0.02901,
                0.18176,
                0.12431,
                0.0,
            ),
            (
                -0.02232,
                0.10567,
                -0.03142,
                -0.01404,
                -0.09528,
                -0.13367,
                0.16405,
                0.0722,
                0.01437,
                -0.13508,
                -0.01338,
                0.16033,
                -0.12796,
                0.0,
            ),
        ),
        (
            (
                -0.00696,
                0.07126,
                0.01644,
                0.02715,
                -0.02951,
                0.08594,
                0.00206,
                -0.22495,
                -0.45263,
                0.00209,
                0.0428,
                0.02893,
                -0.01707,
                0.0,
            ),
            (
                0.01218,
                -0.07196,
                -0.01258,
                0.12089,
                -0.39453,
                0.07952,
                0.09448,
                0.21244,
                0.18738,
                0.06955,
                -0.16839,
                0.75737,
                -0.03096,
                0.0,
            ),
            (
                0.0312,
                -0.13714,
                0.08196,
                0.10544,
                0.02948,
                -0.07396,
                -0.14426,
                0.28446,
                -0.01584,
                0.02598,
                0.72941,
                -0.19711,
                -0.06941,
                0.0,
            ),
        ),
    ),
    feature_range=(
        (
            1.0,
            0.83013,
            1.61153,
            0.2428,
            0.11127,
            0.18601,
            0.16409,
            0.03441,
            0.06512,
            -0.04309,
            -0.146,
            -0.02271,
            -0.01489,
            -1.0,
        ),
        (
            1.0,
            1.17681,
            2.19153,
            0.48644,
            0.65793,
            0.44258,
            0.36312,
            0.11453,
            0.30403,
            0.14615,
            0.00194,
            0.26974,
            0.10936,
            1.0,
        ),
    ),
)
"""Fitted on every cell of the protocol (15 MakeHuman bodies x 9 motions, 5 frames each at
30 fps, the default placement: ``benchmarks/bench_skeleton.py --protocol --fit-all``), Huber-
reweighted, with the fitted frames' feature range; the figures quoted for it are
leave-one-shape-out and leave-one-motion-out refits of the same fit.  The acceptance tests'
four ``BODY_SHAPES`` are not among the fitted bodies."""
