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


def _arm_poses(truth: np.ndarray) -> set[str]:
    """The arm poses of the true joints (T, 20, 3) of a cell: "raised" (a wrist above the
    head), "forward" (a wrist 30 cm or more ahead of its shoulder, below the head)."""
    from stc_service.skeleton.joints import Joint

    poses = set()
    for shoulder, wrist in (
        (Joint.SHOULDER_LEFT, Joint.WRIST_LEFT),
        (Joint.SHOULDER_RIGHT, Joint.WRIST_RIGHT),
    ):
        above = truth[:, wrist, 2] > truth[:, Joint.HEAD, 2]
        if above.any():
            poses.add("raised")
        ahead = (truth[:, wrist] - truth[:, shoulder])[:, :2]
        # the body faces +y in the procedural actions and the takes' facing varies: the reach
        # in the horizontal plane, measured against the trunk's forward (hips' normal)
        hips = truth[:, Joint.HIP_LEFT, :2] - truth[:, Joint.HIP_RIGHT, :2]
        forward = np.stack([hips[:, 1], -hips[:, 0]], axis=1)
        forward /= np.linalg.norm(forward, axis=1, keepdims=True)
        if ((np.sum(ahead * forward, axis=1) > 0.3) & ~above).any():
            poses.add("forward")
    return poses


def test_leaving_one_motion_out_keeps_every_arm_pose_in_the_training_set() -> None:
    motions = protocol.available_motions()
    poses = {
        m.name: _arm_poses(protocol.make_cell("slim-man", m, n_frames=2, fps=30.0).truth)
        for m in motions
    }
    assert poses["arms-raised"] == {"raised"} and "forward" in poses["arms-forward"]
    for left_out in poses:
        kept = set().union(*(p for name, p in poses.items() if name != left_out))
        assert kept >= {"raised", "forward"}, f"without {left_out}: {kept}"
    # the crossed arms: each wrist on the other side of the trunk's midline
    crossed = protocol.make_cell("slim-man", motions[-1], n_frames=2, fps=30.0).truth
    assert motions[-1].name == "arms-crossed"
    from stc_service.skeleton.body_fit import body_frame
    from stc_service.skeleton.joints import Joint

    for joints in crossed:
        local = (joints - joints[Joint.SPINE]) @ body_frame(joints)
        assert local[Joint.WRIST_LEFT, 0] < -0.02 and local[Joint.WRIST_RIGHT, 0] > 0.02


def test_a_cache_cut_to_a_subset_and_merged_back_is_the_same_run() -> None:
    from stc_service.skeleton.body_fit import N_FEATURES

    rng = np.random.default_rng(7)
    n = 12
    run = protocol.ProtocolRun(
        shape=np.repeat(["a", "b", "c"], 4),
        motion=np.tile(np.repeat(["x", "y"], 2), 3),
        cell=np.repeat(np.arange(6), 2),
        joints=rng.normal(size=(n, 20, 3)),
        confidence=rng.uniform(size=(n, 20)),
        features=rng.normal(size=(n, N_FEATURES)),
        truth=rng.normal(size=(n, 20, 3)),
        seconds=rng.uniform(size=n),
        neck_anchored=rng.uniform(size=(n, 2)) > 0.5,
        fps=30.0,
    )
    x_only, y_only = run.subset(None, ["x"]), run.subset(None, ["y"])
    assert set(x_only.motion) == {"x"} and len(x_only.cell) == 6
    assert sorted(set(x_only.cell)) == [0, 1, 2]
    merged = protocol.concat_runs(x_only, y_only)
    assert sorted(set(merged.cell)) == list(range(6))
    order = np.lexsort((run.motion, run.shape))
    back = np.lexsort((merged.motion, merged.shape))
    np.testing.assert_array_equal(merged.joints[back], run.joints[order])
    assert run.subset(["b"], ["y"]).joints.shape == (2, 20, 3)


def test_a_cell_whose_every_mesh_was_rejected_scores_as_missing_not_as_an_error() -> None:
    rng = np.random.default_rng(3)
    truth = rng.normal(size=(3, 20, 3))
    score = protocol.score_cell("a", "x", np.full((3, 20, 3), np.nan), truth, 30.0)
    assert score.completeness == 0.0 and score.pck_5cm == 0.0 and np.isnan(score.mpjpe)
    exact = protocol.score_cell("a", "x", truth.copy(), truth, 30.0)
    assert exact.completeness == 1.0 and exact.pck_2cm == 1.0 and exact.mpjpe == 0.0
