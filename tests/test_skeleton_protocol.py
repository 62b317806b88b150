"""The training and validation protocol of the skeleton (benchmarks/skeleton_protocol.py)."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks import skeleton_protocol as protocol
from drivers.sim.body import BODY_SHAPES, GT_JOINT_NAMES


def test_protocol_spans_the_bodies_and_motions_the_issue_asks_for() -> None:
    shapes = protocol.PROTOCOL_SHAPES
    assert len(shapes) >= 12
    heights = [s.height_m for s in shapes.values() if s.height_m is not None]
    girths = [s.girth for s in shapes.values()]
    assert min(heights) <= 1.5 and max(heights) >= 1.95
    assert min(girths) <= 0.85 and max(girths) >= 1.2
    used = {name for s in shapes.values() for name, _ in s.targets}
    assert len(used) == 12  # every target alone or mixed
    assert any(len(s.targets) > 1 for s in shapes.values())
    # held out by shape from the acceptance tests' bodies
    assert not set(shapes.values()) & set(BODY_SHAPES.values())
    assert len(protocol.PROTOCOL_MOTIONS) >= 6
    assert {m.source for m in protocol.PROTOCOL_MOTIONS if m.is_bvh} == {
        "131_01",
        "131_03",
        "01_01",
        "10_01",
        "10_03",
        "11_01",
    }


def test_held_out_mask_leaves_out_the_shape_and_the_motion() -> None:
    shapes = np.array(["a", "a", "b", "b", "c"])
    motions = np.array(["x", "y", "x", "y", "z"])
    mask = protocol.held_out_mask(shapes, motions, "a", "x")
    assert mask.tolist() == [False, False, False, True, True]


@pytest.mark.parametrize("motion", ["squat", "11_01 kick"])
def test_cells_are_posed_meshes_with_their_true_joints(motion: str) -> None:
    found = [m for m in protocol.available_motions() if m.name == motion]
    if not found:
        pytest.skip(f"motion {motion} needs ../shared/data/bvh (real data, team checkout only)")
    source = found[0]
    cell = protocol.make_cell("heavy-woman", source, n_frames=3, fps=30.0)
    assert cell.vertices.shape[0] == 3 and cell.truth.shape == (3, 20, 3)
    assert np.isfinite(cell.vertices).all() and np.isfinite(cell.truth).all()
    # feet near the floor, the body as tall as its shape (1.63 m) or less when bent
    assert cell.vertices[..., 2].min() > -0.03
    assert cell.vertices[..., 2].max() < 1.63 + 0.03
    head, foot = GT_JOINT_NAMES.index("head"), GT_JOINT_NAMES.index("foot_left")
    assert (cell.truth[:, head, 2] > 1.0).all() and (cell.truth[:, foot, 2] < 0.3).all()
