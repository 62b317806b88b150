"""Arm joints that follow the body in front of the cameras: ``OWN_ARM_PLACEMENT`` (opt-in).

* Shoulders: a heavy or muscular arm is thick all along; judged against a *typical* arm its
  upper-arm rings look webbed and the shoulders fell back to fixed offsets from the neck
  (6-7 cm off).  Judged against the arm's own forearm (``limb_girth``) they stay on the arm.
* Elbows: a bent elbow's ring slides up the upper arm; the elbow now sits where the forearm
  and upper-arm axes meet, as the knee does.

The bodies are protocol shapes (``benchmarks/skeleton_protocol.py``: MakeHuman targets of the
packaged asset), none of which the ring placement was calibrated on.
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import numpy as np
import pytest

from benchmarks import skeleton_protocol as protocol
from drivers.sim.actions import make_action
from drivers.sim.body import PosedBody
from stc_service.export.ply import VISUAL_HULL_COMMENT, write_ply
from stc_service.jobs.meshes import is_visual_hull, read_mesh
from stc_service.jobs.params import MeshReading, PipelineParams
from stc_service.jobs.tasks import mesh_task
from stc_service.skeleton.initial import (
    OWN_ARM_PLACEMENT,
    SURFACE_PARAMS,
    FrameSkeleton,
    InitialParams,
    initial_skeleton,
    limb_girth,
)
from stc_service.skeleton.joints import Joint
from stc_service.skeleton.mesh import clean_mesh, coarsen_mesh
from stc_service.skeleton.segment import Limb, segment_body

SHOULDERS = [Joint.SHOULDER_LEFT, Joint.SHOULDER_RIGHT]
ELBOWS = [Joint.ELBOW_LEFT, Joint.ELBOW_RIGHT]
OWN_ARMS = InitialParams(rings=OWN_ARM_PLACEMENT)
TYPICAL_ARM = InitialParams(
    rings=dataclasses.replace(OWN_ARM_PLACEMENT, arm_girth_levels=(), shoulder_source="auto")
)
ELBOW_AT_RING = InitialParams(rings=dataclasses.replace(OWN_ARM_PLACEMENT, elbow_bend_offset=None))
NECK_FALLBACK = InitialParams(rings=dataclasses.replace(OWN_ARM_PLACEMENT, shoulder_source="auto"))
"""the own-arm placement before the shoulders left the neck fallback"""


@functools.cache
def _posed(shape: str, action: str, t: float) -> PosedBody:
    body = protocol.body_of(shape)
    return body.pose(make_action(action, body).pose_at(t))


def _skeleton(posed: PosedBody, params: InitialParams | None = None) -> FrameSkeleton:
    return initial_skeleton(posed.vertices.astype(np.float64), posed.faces, params)


def _errors(sk: FrameSkeleton, truth: np.ndarray, joints: list[Joint]) -> np.ndarray:
    return np.asarray(np.linalg.norm(sk.joints[joints] - truth[joints], axis=1))


def test_a_heavy_bodys_shoulders_stay_on_its_own_arms() -> None:
    # the protocol's arm-stretch cell starts here: arms rising, clear of the trunk
    posed = _posed("heavy-man", "arm-stretch", 0.7)
    own = _skeleton(posed, OWN_ARMS)
    typical = _skeleton(posed, TYPICAL_ARM)
    own_err, typical_err = (
        _errors(own, posed.joints, SHOULDERS),
        _errors(typical, posed.joints, SHOULDERS),
    )
    print(f"\nheavy man shoulders: own arm {own_err * 100} cm, typical arm {typical_err * 100} cm")
    assert typical.neck_anchored.all()  # the regression this guards: thick arm = "webbed"
    assert not own.neck_anchored.any()
    assert own_err.max() < 0.025  # measured 1.8 cm (neck-anchored: 2.7 cm)
    assert own_err.mean() < typical_err.mean() - 0.005


def _cmu_motion(name: str) -> protocol.MotionSource:
    """One of the protocol's CMU takes; skips where ../shared is absent."""
    found = [m for m in protocol.available_motions() if m.name == name]
    if not found:
        pytest.skip(f"the CMU {name} needs ../shared/data/bvh (real data, team checkout only)")
    return found[0]


def test_a_muscular_bodys_shoulders_stay_on_its_arms_in_a_kick() -> None:
    """The muscular heavy man's upper arm is wider than even its own forearm predicts; some of
    its rings got trimmed as webbed and the shoulders fell back to the neck (9-11 cm off)."""
    motion = _cmu_motion("10_03 kick")
    cell = protocol.make_cell("muscular-heavy-man", motion, n_frames=1, fps=30.0)
    vertices, truth = cell.vertices[0], cell.truth[0]
    own = initial_skeleton(vertices, cell.faces, OWN_ARMS)
    fallback = initial_skeleton(vertices, cell.faces, NECK_FALLBACK)
    own_err, fallback_err = _errors(own, truth, SHOULDERS), _errors(fallback, truth, SHOULDERS)
    print(f"\nmuscular heavy man, kick: shoulders {own_err * 100} cm, neck {fallback_err * 100} cm")
    assert fallback.neck_anchored.all()  # the regression this guards
    assert not own.neck_anchored.any()
    # measured 1.7 / 3.6 cm (5.5 / 5.3 before the shoulder bulk; neck fallback 10.8 / 8.6 cm)
    assert own_err.max() < 0.045
    assert own_err.mean() < fallback_err.mean() - 0.03


@pytest.mark.parametrize(("shape", "thick"), [("heavy-man", True), ("slim-woman", False)])
def test_arm_girth_is_measured_against_the_typical_forearm(shape: str, thick: bool) -> None:
    posed = _posed(shape, "walk", 1.0)
    params = InitialParams()
    working = coarsen_mesh(
        clean_mesh(posed.vertices.astype(np.float64), posed.faces),
        params.segment.max_graph_vertices,
    )
    seg = segment_body(working, params.segment, np.array([0.0, 1.0, 0.0]))
    girths = [
        limb_girth(seg, limb, OWN_ARM_PLACEMENT.arm_girth_levels, params.rings)
        for limb in (
            Limb.ARM_L,
            Limb.ARM_R,
        )
    ]
    print(f"\n{shape} arm girth {girths}")
    if thick:
        assert min(girths) > 1.15
    else:
        assert girths == [1.0, 1.0]  # a slim arm keeps the typical webbing test
    assert limb_girth(seg, Limb.ARM_L, (), params.rings) == 1.0


def test_a_bent_elbow_sits_where_its_bone_axes_meet() -> None:
    motion = _cmu_motion("11_01 kick")
    # arms bent 45-55 degrees, a body the ring levels were not calibrated on
    cell = protocol.make_cell("african-female-young", motion, n_frames=1, fps=4.0)
    posed_v, truth = cell.vertices[0], cell.truth[0]
    meet = initial_skeleton(posed_v, cell.faces, OWN_ARMS)
    ring = initial_skeleton(posed_v, cell.faces, ELBOW_AT_RING)
    meet_err, ring_err = _errors(meet, truth, ELBOWS), _errors(ring, truth, ELBOWS)
    print(f"\nbent elbows: axes {meet_err * 100} cm, rings {ring_err * 100} cm")
    assert meet_err.max() < 0.015
    assert ring_err.min() > 0.018  # the ring slid up the upper arm


def test_an_imported_surface_gets_its_own_arms_and_a_reconstruction_the_default(
    tmp_path: Path,
) -> None:
    """The worker's mesh task (``stc skeleton``, the API's mesh import) places the arms of
    a surface against their own girth; our visual hulls keep the defaults."""
    posed = _posed("heavy-man", "arm-stretch", 0.7)
    mesh_path = tmp_path / "000000.ply"
    write_ply(mesh_path, posed.vertices.astype(np.float64), posed.faces)
    outcome = mesh_task(str(mesh_path), 0, str(tmp_path / "out"), PipelineParams(mesh_folder="."))
    assert outcome.ok, outcome.problems
    joints = outcome.joints_array()
    errors = np.linalg.norm(joints[SHOULDERS] - posed.joints[SHOULDERS], axis=1)
    assert errors.max() < 0.025  # own arms 1.8 cm; the default's neck anchor 2.7 cm
    # the same body written as our reconstruction writes its meshes: the default placement
    hull_path = tmp_path / "hull" / "000000.ply"
    hull_path.parent.mkdir()
    write_ply(hull_path, posed.vertices.astype(np.float64), posed.faces, VISUAL_HULL_COMMENT)
    assert is_visual_hull(hull_path) and not is_visual_hull(mesh_path)
    as_hull = mesh_task(str(hull_path), 0, str(tmp_path / "out_hull"), PipelineParams())
    read_back = read_mesh(hull_path, MeshReading())
    default = initial_skeleton(*read_back, None).joints
    assert np.allclose(as_hull.joints_array(), default, atol=1e-6, equal_nan=True)
    assert not np.allclose(as_hull.joints_array(), joints, atol=1e-3, equal_nan=True)
    assert PipelineParams().skeleton_for("surface") is SURFACE_PARAMS
    assert PipelineParams().skeleton_for("hull") is None  # initial_skeleton's defaults
    chosen = InitialParams(correction=None)
    assert PipelineParams(skeleton=chosen).skeleton_for("surface") is chosen
