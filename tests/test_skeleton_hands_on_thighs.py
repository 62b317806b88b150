"""A short, girth-1.05 body with its arms at its sides or crossed: every joint, hands as hands.

The protocol's asian-female-old body (1.50 m, girth 1.05) is left/right mirror-symmetric, so
its two feet end at vertices exactly the same geodesic distance from the centre.  The
extremity search used to break that tie inconsistently and lose one foot; the layout then
read the two hands and the one foot as three equally far tips and rejected every mesh
(docs/skeleton-method.md, "Ninth round, continued").  Ground truth: the simulated body's
posed joints.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
import scipy.sparse as sp

from drivers.sim.actions import make_action
from drivers.sim.body import BodyModel, BodyShape, load_body_asset
from stc_service.skeleton.geodesic import persistent_maxima
from stc_service.skeleton.initial import SURFACE_PARAMS, initial_skeleton
from stc_service.skeleton.joints import Joint

OLD_WOMAN = BodyShape(targets=(("asian-female-old", 1.0),), height_m=1.50, girth=1.05)
"""benchmarks/skeleton_protocol.py's asian-female-old body"""

MAX_HAND_ERROR_M = 0.025
MAX_JOINT_ERROR_M = 0.045
MAX_MPJPE_M = 0.02


@functools.cache
def _old_woman() -> BodyModel:
    return BodyModel(load_body_asset(), OLD_WOMAN)


def test_two_tied_maxima_are_both_found() -> None:
    # layout 1 - 0 - 2: two peaks of the same value either side of a valley numbered first
    graph = sp.coo_matrix((np.ones(2), ([0, 0], [1, 2])), shape=(3, 3))
    graph = (graph + graph.T).tocsr()
    maxima, persistence = persistent_maxima(graph, np.array([1.0, 3.0, 3.0]))
    assert sorted(maxima.tolist()) == [1, 2]
    assert persistence.tolist() == pytest.approx([2.0, 2.0])


@pytest.mark.parametrize(
    ("action", "t"),
    [("arm-stretch", 0.0), ("arms-crossed", 1.0)],
    ids=["arms-hanging", "arms-crossed"],
)
def test_old_woman_places_every_joint_with_her_hands_as_hands(action: str, t: float) -> None:
    body = _old_woman()
    posed = body.pose(make_action(action, body).pose_at(t))
    mirrored_right_foot = posed.joints[Joint.FOOT_RIGHT] * np.array([-1.0, 1.0, 1.0])
    assert np.allclose(posed.joints[Joint.FOOT_LEFT], mirrored_right_foot)  # the tie's cause
    # a body's own surface, as an imported mesh gets it (the defaults are a visual hull's)
    sk = initial_skeleton(posed.vertices.astype(np.float64), body.faces, SURFACE_PARAMS)
    error = np.linalg.norm(sk.joints - posed.joints, axis=1)
    for hand in (Joint.HAND_LEFT, Joint.HAND_RIGHT):
        assert error[hand] < MAX_HAND_ERROR_M, f"{hand.name} {100 * error[hand]:.1f} cm off"
    worst = Joint(int(np.argmax(error)))
    assert error.max() < MAX_JOINT_ERROR_M, f"{worst.name} {100 * error.max():.1f} cm off"
    assert error.mean() < MAX_MPJPE_M
