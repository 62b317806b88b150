"""The standing arm poses the skeleton protocol adds (``drivers.sim.actions.ARM_ACTIONS``):
each stays in the volume with the feet on the floor, loops, and really holds its pose."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.sim.actions import ARM_ACTIONS, make_action
from drivers.sim.body import BODY_SHAPES, BodyModel, load_body_asset
from stc_service.skeleton.joints import Joint

SHAPES = ("default", "broad")
"""the thinnest-armed and the widest of ``BODY_SHAPES`` (the crossed forearms' clearance)"""
HOLD_S = 1.5
"""seconds into each arm action: the middle of its held pose"""


@pytest.fixture(scope="module")
def bodies() -> dict[str, BodyModel]:
    asset = load_body_asset()
    return {name: BodyModel(asset, BODY_SHAPES[name]) for name in SHAPES}


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("action", ARM_ACTIONS)
def test_arm_action_stays_in_the_volume_feet_planted_and_loops(
    bodies: dict[str, BodyModel], action: str, shape: str
) -> None:
    body = bodies[shape]
    motion = make_action(action, body)
    assert 2.0 <= motion.duration_s <= 8.0
    soles = body.sole_vertex_indices()
    for t in np.linspace(0.0, motion.duration_s, 9):
        vertices = body.pose(motion.pose_at(float(t))).vertices
        assert np.isfinite(vertices).all()
        assert (np.abs(vertices[:, :2]) < 1.0).all() and vertices[:, 2].max() < 2.3
        assert abs(float(vertices[soles, 2].min())) < 0.01, "the feet leave the floor"
    first, last = body.pose(motion.pose_at(0.0)), body.pose(motion.pose_at(motion.duration_s))
    np.testing.assert_allclose(first.vertices, last.vertices, atol=1e-6)


def _held(body: BodyModel, action: str) -> np.ndarray:
    return body.pose(make_action(action, body).pose_at(HOLD_S)).joints


@pytest.mark.parametrize("shape", SHAPES)
def test_arms_forward_and_raised_hold_their_pose(bodies: dict[str, BodyModel], shape: str) -> None:
    body = bodies[shape]
    forward = _held(body, "arms-forward")
    for shoulder, wrist in (
        (Joint.SHOULDER_LEFT, Joint.WRIST_LEFT),
        (Joint.SHOULDER_RIGHT, Joint.WRIST_RIGHT),
    ):
        reach = forward[wrist] - forward[shoulder]
        assert reach[1] > 0.35, "the arm points forward"
        assert abs(reach[2]) < 0.06, "at shoulder height"
    raised = _held(body, "arms-raised")
    for wrist in (Joint.WRIST_LEFT, Joint.WRIST_RIGHT):
        assert raised[wrist, 2] > raised[Joint.HEAD, 2] + 0.1, "the hands above the head"
        assert raised[wrist, 1] > raised[Joint.SHOULDER_CENTER, 1], "raised in front"


def _segment_distance(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray) -> float:
    steps = np.linspace(0.0, 1.0, 60)[:, None]
    a, b = a0 + steps * (a1 - a0), b0 + steps * (b1 - b0)
    return float(np.min(np.linalg.norm(a[:, None] - b[None], axis=2)))


@pytest.mark.parametrize("shape", SHAPES)
def test_arms_crossed_cross_in_front_of_the_trunk(bodies: dict[str, BodyModel], shape: str) -> None:
    body = bodies[shape]
    joints = _held(body, "arms-crossed")
    rest = body.pose(make_action("arms-crossed", body).pose_at(0.0))
    # the subject's left is at -x: each wrist has crossed the midline to the other side
    assert joints[Joint.WRIST_LEFT, 0] > 0.02 and joints[Joint.WRIST_RIGHT, 0] < -0.02
    for wrist in (Joint.WRIST_LEFT, Joint.WRIST_RIGHT):
        near = np.abs(rest.vertices[:, 2] - joints[wrist, 2]) < 0.03
        near &= np.abs(rest.vertices[:, 0] - joints[wrist, 0]) < 0.04
        chest_front = float(rest.vertices[near, 1].max())
        assert joints[wrist, 1] > chest_front + 0.02, "the wrist is in front of the trunk"
    between = _segment_distance(
        joints[Joint.ELBOW_LEFT],
        joints[Joint.WRIST_LEFT],
        joints[Joint.ELBOW_RIGHT],
        joints[Joint.WRIST_RIGHT],
    )
    assert between > 0.04, "the forearms pass through each other"
