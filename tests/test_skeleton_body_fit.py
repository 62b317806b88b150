"""The body-fit correction of the trunk joints (stc_service/skeleton/body_fit.py)."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.sim.body import BODY_SHAPES, BodyModel, load_body_asset
from stc_service.skeleton.body_fit import (
    CORRECTED_JOINTS,
    FITTED_JOINTS,
    HUBER_K,
    N_FEATURES,
    POSE_FEATURES,
    POSE_JOINTS,
    BodyCorrection,
    apply_correction,
    body_frame,
    correct_sequence,
    correction_offsets,
    fit_correction,
    trunk_pitch,
)
from stc_service.skeleton.initial import InitialParams, initial_skeleton
from stc_service.skeleton.joints import Joint
from tests.skeleton_synth import REST_POSE


def _turned(joints: np.ndarray, yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return joints @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]).T


def test_body_frame_points_left_forward_and_up() -> None:
    # the stick figure faces +y with its left at -x
    frame = body_frame(REST_POSE)
    assert frame is not None
    np.testing.assert_allclose(frame[:, 0], [-1.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(frame[:, 1], [0.0, 1.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(frame[:, 2], [0.0, 0.0, 1.0], atol=1e-9)
    missing = REST_POSE.copy()
    missing[Joint.HIP_LEFT] = np.nan
    assert body_frame(missing) is None


def _model_weights(rng: np.random.Generator, scale: float) -> np.ndarray:
    """(len(FITTED_JOINTS), 3, N_FEATURES) random weights of the correction's own form: no
    pose feature for a joint outside ``POSE_JOINTS``."""
    weights = rng.normal(0.0, scale, (len(FITTED_JOINTS), 3, N_FEATURES))
    for k, joint in enumerate(FITTED_JOINTS):
        if joint not in POSE_JOINTS:
            weights[k][:, list(POSE_FEATURES)] = 0.0
    return weights


def test_fit_recovers_a_known_linear_offset_in_the_body_frame() -> None:
    """Truth = placed + frame @ (W f): the fit finds W, for bodies turned any way, and the
    right side follows the left one mirrored in x; the joints outside ``POSE_JOINTS`` get no
    pose coefficient."""
    rng = np.random.default_rng(7)
    truth_w = _model_weights(rng, 0.05)
    correction = BodyCorrection(tuple(tuple(tuple(r) for r in c) for c in truth_w))
    placed, features, truth = [], [], []
    for _ in range(200):
        joints = _turned(REST_POSE + rng.normal(0.0, 0.01, REST_POSE.shape), rng.uniform(0, 6.3))
        f = np.concatenate([[1.0], rng.uniform(0.1, 1.0, N_FEATURES - 1)])
        placed.append(joints)
        features.append(f)
        truth.append(apply_correction(joints, f, correction))
    fitted = fit_correction(np.array(placed), np.array(features), np.array(truth), ridge=0.0)
    np.testing.assert_allclose(fitted.matrix(), truth_w, atol=1e-4)
    offsets = correction_offsets(features[0], correction)
    left = CORRECTED_JOINTS.index(Joint.HIP_LEFT)
    right = CORRECTED_JOINTS.index(Joint.HIP_RIGHT)
    np.testing.assert_allclose(offsets[right], offsets[left] * [-1.0, 1.0, 1.0])


def test_the_neck_follows_each_frames_pitch_while_the_body_is_the_takes() -> None:
    """One body per take, the pose per frame: in the second pass the body's features are the
    take's medians, the trunk's pitch stays each frame's own, and only the neck and the head
    move with it."""
    lean = np.radians(30.0)  # the stick figure bends forward about its hips
    c, s = np.cos(lean), np.sin(lean)
    hips = 0.5 * (REST_POSE[Joint.HIP_LEFT] + REST_POSE[Joint.HIP_RIGHT])
    bent = (REST_POSE - hips) @ np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]) + hips
    assert abs(trunk_pitch(REST_POSE)) < 1e-9
    assert trunk_pitch(bent) == pytest.approx(-s, abs=1e-9)
    pitch = POSE_FEATURES[0]
    weights = np.zeros((len(FITTED_JOINTS), 3, N_FEATURES))
    for k, joint in enumerate(FITTED_JOINTS):
        weights[k, 1, 1] = 0.01  # every joint 1 cm forward per unit of feature 1 (a size)
        if joint in POSE_JOINTS:
            weights[k, 1, pitch] = 0.1  # 10 cm forward per unit of pitch
    correction = BodyCorrection(tuple(tuple(tuple(r) for r in c) for c in weights))
    features = np.ones((3, N_FEATURES))
    features[:, 1] = [1.0, 5.0, 1.0]  # one frame mismeasured the body: the median is 1
    features[:, pitch] = [0.0, -s, 0.0]
    placed = np.array([REST_POSE, bent, REST_POSE])
    out = correct_sequence(placed, features, correction)
    for frame_index, own_pitch in ((0, 0.0), (1, -s)):
        frame = body_frame(placed[frame_index])
        assert frame is not None
        forward = (out[frame_index] - placed[frame_index]) @ frame[:, 1]  # (20,) metres
        for joint in CORRECTED_JOINTS:
            expected = 0.01 + (0.1 * own_pitch if joint in POSE_JOINTS else 0.0)
            assert forward[joint] == pytest.approx(expected, abs=1e-9), joint.name


def _mixed_bodies(
    rng: np.random.Generator, truth_w: np.ndarray, n: int, unlike: float, shift: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """n frames whose truth is placed + frame @ (W f) plus 3 mm noise, except a fraction
    ``unlike`` (one body unlike the others) whose joints all sit ``shift`` metres further
    forward.  Returns placed, features, truth (N, 20, 3 / N_FEATURES) and the (N,) bool mask
    of the unlike frames."""
    correction = BodyCorrection(tuple(tuple(tuple(r) for r in c) for c in truth_w))
    placed, features, truth = [], [], []
    odd = rng.uniform(size=n) < unlike
    for k in range(n):
        yaw = rng.uniform(0, 6.3)
        joints = _turned(REST_POSE + rng.normal(0.0, 0.01, REST_POSE.shape), yaw)
        f = np.concatenate([[1.0], rng.uniform(0.1, 1.0, N_FEATURES - 1)])
        true = apply_correction(joints, f, correction) + rng.normal(0.0, 0.003, joints.shape)
        if odd[k]:
            frame = body_frame(joints)
            assert frame is not None
            true = true + frame @ np.array([0.0, shift, 0.0])
        placed.append(joints)
        features.append(f)
        truth.append(true)
    return np.array(placed), np.array(features), np.array(truth), odd


def test_robust_fit_is_not_pulled_by_one_body_unlike_the_others() -> None:
    """One body in seven whose joints sit 6 cm off (as the muscular heavy man's do in the
    protocol): least squares moves every other body's correction towards it (9 mm), the Huber
    fit much less (2 mm)."""
    rng = np.random.default_rng(5)
    truth_w = _model_weights(rng, 0.02)
    placed, features, truth, odd = _mixed_bodies(rng, truth_w, 400, 1.0 / 7.0, 0.06)
    known = BodyCorrection(tuple(tuple(tuple(r) for r in c) for c in truth_w))
    joints = list(CORRECTED_JOINTS)
    wanted = np.array(
        [apply_correction(j, f, known) for j, f in zip(placed, features, strict=True)]
    )
    errors = {}
    for name, huber in (("least squares", None), ("huber", HUBER_K)):
        fit = fit_correction(placed, features, truth, ridge=0.0, huber=huber)
        moved = np.array(
            [apply_correction(j, f, fit) for j, f in zip(placed, features, strict=True)]
        )
        errors[name] = float(
            np.mean(np.linalg.norm(moved[~odd][:, joints] - wanted[~odd][:, joints], axis=2))
        )
    assert errors["least squares"] > 0.006, errors  # measured 9.4 mm
    assert errors["huber"] < 0.003, errors  # measured 2.3 mm
    assert errors["huber"] < 0.4 * errors["least squares"], errors


def test_correction_is_bounded_by_the_bodies_it_was_fitted_on() -> None:
    """A body beyond every fitted one (a feature past the fitted range) is corrected as the
    nearest fitted body; inside the range nothing changes."""
    rng = np.random.default_rng(9)
    truth_w = _model_weights(rng, 0.02)
    placed, features, truth, _ = _mixed_bodies(rng, truth_w, 200, 0.0, 0.0)
    fit = fit_correction(placed, features, truth)
    assert fit.feature_range is not None
    low, high = (np.array(r) for r in fit.feature_range)
    np.testing.assert_allclose(low[1:], features[:, 1:].min(axis=0), atol=1e-5)
    np.testing.assert_allclose(high[1:], features[:, 1:].max(axis=0), atol=1e-5)
    inside = features[0]
    np.testing.assert_array_equal(
        correction_offsets(inside, fit), correction_offsets(fit.clip(inside), fit)
    )
    beyond = inside.copy()
    beyond[3] = high[3] + 0.5  # half a metre wider in the pelvis than any fitted body
    edge = beyond.copy()
    edge[3] = high[3]
    np.testing.assert_allclose(correction_offsets(beyond, fit), correction_offsets(edge, fit))
    assert not np.allclose(correction_offsets(edge, fit), correction_offsets(inside, fit))


def test_correction_leaves_the_frame_alone_without_features() -> None:
    correction = BodyCorrection(
        tuple(tuple(tuple([0.1] * N_FEATURES) for _ in range(3)) for _ in FITTED_JOINTS)
    )
    features = np.full(N_FEATURES, np.nan)
    np.testing.assert_array_equal(apply_correction(REST_POSE, features, correction), REST_POSE)


@pytest.mark.parametrize("shape", ["broad", "short-slim"])
def test_measured_features_follow_the_body(shape: str) -> None:
    """Pelvis depth, chest width and depth and the thigh radius grow with the body's girth
    (the pelvis' width need not: the broad body is the male target, narrower in the hips)."""
    asset = load_body_asset()
    feats = {}
    for name in ("default", shape):
        body = BodyModel(asset, BODY_SHAPES[name])
        posed = body.pose(body.identity_pose())
        sk = initial_skeleton(posed.vertices.astype(np.float64), posed.faces, InitialParams())
        assert np.isfinite(sk.features).all()
        feats[name] = sk.features
    ratio = feats[shape][4:8] / feats["default"][4:8]
    girth = BODY_SHAPES[shape].girth
    if girth > 1:
        assert (ratio > 1.02).all(), ratio
    else:
        assert (ratio < 0.98).all(), ratio


def test_neck_anchored_shoulders_move_with_the_corrected_neck() -> None:
    """A shoulder placed at an offset from shoulder_center keeps that offset when the
    correction moves the neck; an arm-placed shoulder stays where its arm put it."""
    rng = np.random.default_rng(11)
    weights = rng.normal(0.0, 0.02, (len(FITTED_JOINTS), 3, N_FEATURES))
    correction = BodyCorrection(tuple(tuple(tuple(r) for r in c) for c in weights))
    features = np.concatenate([[1.0], rng.uniform(0.1, 1.0, N_FEATURES - 1)])
    placed = _turned(REST_POSE, 0.7)
    moved = apply_correction(placed, features, correction, np.array([True, False]))
    neck = moved[Joint.SHOULDER_CENTER] - placed[Joint.SHOULDER_CENTER]
    assert np.linalg.norm(neck) > 0.005
    np.testing.assert_allclose(
        moved[Joint.SHOULDER_LEFT] - placed[Joint.SHOULDER_LEFT], neck, atol=1e-12
    )
    np.testing.assert_array_equal(moved[Joint.SHOULDER_RIGHT], placed[Joint.SHOULDER_RIGHT])
