"""The head's tip moves to the crown when the head extremity lies in the face.

On the muscular heavy man walking (a protocol body and motion) the geodesic maximum of the
head lies in the face: its ring measures no head girth, and the head joint placed from it
was 19.9 cm off, shoulder_center 10.5 cm (docs/skeleton-method.md, fifth round).
"""

from __future__ import annotations

import functools

import numpy as np

from benchmarks import skeleton_protocol as protocol
from stc_service.skeleton.crown import crown_tip
from stc_service.skeleton.initial import (
    OWN_ARM_PLACEMENT,
    InitialParams,
    initial_skeleton,
)
from stc_service.skeleton.joints import Joint
from stc_service.skeleton.mesh import clean_mesh, coarsen_mesh
from stc_service.skeleton.segment import (
    HEAD_FROM_CENTRAL,
    HEAD_TIP_ON_CROWN,
    Limb,
    SegmentParams,
    segment_body,
)

RINGS_ALONE = InitialParams(rings=OWN_ARM_PLACEMENT, correction=None)


@functools.cache
def _walk_frame() -> protocol.Cell:
    walk = next(m for m in protocol.PROTOCOL_MOTIONS if m.name == "walk")
    return protocol.make_cell("muscular-heavy-man", walk, n_frames=1, fps=30.0)


def test_a_head_tip_in_the_face_moves_to_the_crown() -> None:
    cell = _walk_frame()
    vertices, truth = cell.vertices[0], cell.truth[0]
    working = coarsen_mesh(clean_mesh(vertices, cell.faces), SegmentParams().max_graph_vertices)
    seg = segment_body(working, SegmentParams(), np.array([0.0, 1.0, 0.0]))
    assert HEAD_FROM_CENTRAL in seg.problems and HEAD_TIP_ON_CROWN in seg.problems
    head = seg.limbs[Limb.HEAD]
    assert head is not None
    tip = working.vertices[head.tip]
    # the crown: within 3 cm of the highest point of the (upright, walking) body, and above
    # the true head joint, where the face's tip was 12 cm below it
    assert float(working.vertices[:, 2].max() - tip[2]) < 0.03
    assert tip[2] > truth[Joint.HEAD, 2]

    sk = initial_skeleton(vertices, cell.faces, RINGS_ALONE)
    error = np.linalg.norm(sk.joints - truth, axis=1)
    assert error[Joint.HEAD] < 0.08  # was 0.199 from the face's tip
    assert error[Joint.SHOULDER_CENTER] < 0.06  # was 0.105
    # the confidences still say the head's label was uncertain
    assert sk.confidence[Joint.HEAD] < 0.5


def test_the_crown_is_the_head_point_farthest_from_the_feet() -> None:
    # a path graph of 10 vertices: feet distance rises to vertex 6, head tip at vertex 4
    feet = np.array([0.0, 0.2, 0.4, 0.6, 0.8, 0.9, 1.0, 0.95, np.inf, 0.1])
    head = np.abs(np.arange(10.0) - 4) * 0.05
    assert crown_tip(head, feet, scale=1.0) == 6
    # nothing of the head within reach: no crown
    assert crown_tip(head + 1.0, feet, scale=1.0) is None
