"""The inside step leaves a deep joint alone where the skin folds into the body.

``keep_inside`` moves a joint that its nearest vertices' tangent planes put less than
``min_joint_depth`` under the surface.  Where a heavy thigh is raised against the belly
(the 11_01 soccer kick), the skin nearest the hip_center is folded into the body and its
normals point the wrong way: the joint, 8.5 cm from every vertex, was pushed 7 cm forward.
"""

from __future__ import annotations

import numpy as np

from benchmarks import skeleton_protocol as protocol
from stc_service.skeleton.initial import OWN_ARM_PLACEMENT, InitialParams, initial_skeleton
from stc_service.skeleton.joints import Joint
from stc_service.skeleton.mesh import winding_number


def test_winding_number_tells_inside_from_outside() -> None:
    # a unit cube, faces wound outward
    vertices = np.array([[x, y, z] for x in (0.0, 1.0) for y in (0.0, 1.0) for z in (0.0, 1.0)])
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    faces = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))])
    assert abs(winding_number(np.array([0.5, 0.5, 0.5]), vertices, faces) - 1.0) < 1e-9
    assert abs(winding_number(np.array([0.9, 0.1, 0.2]), vertices, faces) - 1.0) < 1e-9
    assert abs(winding_number(np.array([1.5, 0.5, 0.5]), vertices, faces)) < 1e-9
    # wound inward: the magnitude still says inside
    assert abs(winding_number(np.array([0.5, 0.5, 0.5]), vertices, faces[:, ::-1]) + 1.0) < 1e-9


def test_a_joint_deep_in_a_folded_body_is_not_pushed_out() -> None:
    kick = next(m for m in protocol.PROTOCOL_MOTIONS if m.name == "11_01 kick")
    cell = protocol.make_cell("heavy-man", kick, n_frames=1, fps=30.0)
    vertices, truth = cell.vertices[0], cell.truth[0]
    sk = initial_skeleton(vertices, cell.faces, InitialParams(rings=OWN_ARM_PLACEMENT))
    error = np.linalg.norm(sk.joints - truth, axis=1)
    assert error[Joint.HIP_CENTER] < 0.035  # was 0.093 pushed along the folded skin's normals
    # and it is still inside the body
    assert abs(winding_number(sk.joints[Joint.HIP_CENTER], vertices, cell.faces)) > 0.5
