"""A bent knee's shin shift follows the body's own calf (``knee_shift_by_girth``).

The shin's ring centroids sit behind the tibia by a share of the calf's thickness, so the
shin axis is moved forward before it meets the thigh axis.  With one shift in units of the
leg's length a slim calf was over-corrected and a thick one under-corrected; in units of
the shin's own girth neither is (docs/skeleton-method.md, fifth round).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from benchmarks import skeleton_protocol as protocol
from stc_service.skeleton.initial import OWN_ARM_PLACEMENT, InitialParams, initial_skeleton
from stc_service.skeleton.joints import Joint

GIRTH_SHIFT = InitialParams(rings=OWN_ARM_PLACEMENT, correction=None)
LENGTH_SHIFT = InitialParams(
    rings=dataclasses.replace(OWN_ARM_PLACEMENT, knee_shift_by_girth=False), correction=None
)
KNEES = [Joint.KNEE_LEFT, Joint.KNEE_RIGHT]


@pytest.mark.parametrize(
    ("shape", "limit_m"),
    [("slim-man", 0.016), ("heavy-woman", 0.007)],  # was 2.3 cm and 0.9-1.0 cm
)
def test_a_bent_knee_sits_where_its_own_calf_puts_it(shape: str, limit_m: float) -> None:
    squat = next(m for m in protocol.PROTOCOL_MOTIONS if m.name == "squat")
    cell = protocol.make_cell(shape, squat, n_frames=1, fps=30.0)
    vertices, truth = cell.vertices[0], cell.truth[0]
    girth = initial_skeleton(vertices, cell.faces, GIRTH_SHIFT).joints[KNEES]
    length = initial_skeleton(vertices, cell.faces, LENGTH_SHIFT).joints[KNEES]
    girth_error = np.linalg.norm(girth - truth[KNEES], axis=1)
    length_error = np.linalg.norm(length - truth[KNEES], axis=1)
    assert (girth_error < limit_m).all()
    assert (girth_error < length_error - 0.003).all()
