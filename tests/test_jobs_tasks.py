"""The per-frame and per-sequence tasks, called directly (no cluster)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest
from scipy.spatial import cKDTree

from stc_service.jobs.meshes import MeshReadError, list_mesh_files, read_mesh
from stc_service.jobs.outcome import FrameOutcome, points_from_array
from stc_service.jobs.outputs import JobOutputs
from stc_service.jobs.params import MeshReading, PipelineParams
from stc_service.jobs.tasks import LOST_FRAME, mesh_task, sequence_task
from stc_service.skeleton.joints import LEFT_ARM, N_JOINTS, RIGHT_ARM
from tests.test_jobs_helpers import body_sequence, write_mesh_folder

FPS = 15.0


@pytest.fixture(scope="module")
def bodies() -> tuple[list[tuple[np.ndarray, np.ndarray]], np.ndarray]:
    return body_sequence(8)


@pytest.mark.parametrize(("units", "up", "obj_every"), [("mm", "y", 0), ("cm", "z", 1)])
def test_mesh_task_turns_file_units_and_axes_into_world_metres(
    tmp_path: Path, bodies, units: str, up: str, obj_every: int
) -> None:
    meshes, truth = bodies
    (path,) = write_mesh_folder(tmp_path / "in", meshes[:1], units, up, obj_every)
    assert path.suffix == (".obj" if obj_every else ".ply")
    params = PipelineParams(mesh_reading=MeshReading(up=up, units=units))  # type: ignore[arg-type]

    vertices, _ = read_mesh(path, params.mesh_reading)
    # back in world metres, +z up (an OBJ reader may reorder vertices: compare as point sets)
    gap, _ = cKDTree(meshes[0][0]).query(vertices)
    assert gap.max() < 1e-4

    outcome = mesh_task(str(path), 0, str(tmp_path / "out"), params)
    assert outcome.ok, outcome.error
    error = np.linalg.norm(outcome.joints_array() - truth[0], axis=1)
    assert np.isfinite(error).all()
    assert error.mean() < 0.04, f"mean joint error {error.mean():.3f} m"
    stored = JobOutputs(tmp_path / "out").read_outcome(0)
    assert stored == outcome


def test_bad_meshes_are_recorded_not_raised(tmp_path: Path) -> None:
    folder = tmp_path / "in"
    folder.mkdir()
    (folder / "a_garbage.ply").write_bytes(b"ply\nthis is not a mesh\n")
    sphere = o3d.geometry.TriangleMesh.create_sphere(radius=0.4, resolution=30)
    o3d.io.write_triangle_mesh(str(folder / "b_sphere.ply"), sphere.translate((0, 0, 1.0)))
    files = list_mesh_files(folder)
    assert [p.name for p in files] == ["a_garbage.ply", "b_sphere.ply"]

    garbage = mesh_task(str(files[0]), 0, str(tmp_path / "out"), PipelineParams())
    sphere_outcome = mesh_task(str(files[1]), 1, str(tmp_path / "out"), PipelineParams())
    assert not garbage.ok and garbage.stage == "read" and "a_garbage.ply" in garbage.error
    assert not sphere_outcome.ok and sphere_outcome.stage == "skeleton"
    assert "not a person" in sphere_outcome.error
    assert JobOutputs(tmp_path / "out").stored_indices() == [0, 1]
    with pytest.raises(MeshReadError, match="no .ply or .obj"):
        list_mesh_files(tmp_path / "out")


def test_frame_outcome_json_round_trip() -> None:
    joints = np.arange(60, dtype=float).reshape(20, 3) / 10
    joints[4] = np.nan
    outcome = FrameOutcome(
        index=7,
        ok=True,
        mesh_path="/x/000007.ply",
        joints=points_from_array(joints),
        confidence=tuple(np.linspace(0, 1, 20)),
        graph_ok=False,
        problems=("patch graph: no waist",),
        timings={"read": 0.5, "total": 1.25},
        worker="tcp://127.0.0.1:1",
    )
    doc = json.loads(json.dumps(outcome.to_dict(), allow_nan=False))
    back = FrameOutcome.from_dict(doc)
    assert back == outcome
    assert np.array_equal(np.isnan(back.joints_array()), np.isnan(joints))
    assert np.nanmax(np.abs(back.joints_array() - joints)) == 0


def _outcomes_from(joints: np.ndarray, failed: set[int]) -> list[FrameOutcome]:
    out = []
    for k, frame in enumerate(joints):
        if k in failed:
            out.append(FrameOutcome.failure(k, "reconstruct", "no_person: empty hull", {}, "w"))
        else:
            out.append(
                FrameOutcome(
                    index=k, ok=True, joints=points_from_array(frame), confidence=(0.9,) * N_JOINTS
                )
            )
    return out


def test_sequence_task_aligns_and_fills_failed_frames(bodies) -> None:
    _, truth = bodies
    rng = np.random.default_rng(4)
    noisy = truth + rng.normal(0.0, 0.005, truth.shape)
    swapped = noisy.copy()
    swapped[2, list(LEFT_ARM)], swapped[2, list(RIGHT_ARM)] = (
        noisy[2, list(RIGHT_ARM)],
        noisy[2, list(LEFT_ARM)],
    )
    outcomes = _outcomes_from(swapped, failed={5})
    # delivered out of order and with a duplicate: one frame per index in the result
    stages = sequence_task(outcomes[::-1] + outcomes[:1], FPS, PipelineParams())

    assert set(stages) == {"initial", "aligned", "final"}
    for sequence in stages.values():
        assert list(sequence.frame_indices) == list(range(8))
        assert sequence.problems == ((5, "reconstruct: no_person: empty hull"),)
    assert np.isnan(stages["initial"].joints[5]).all()
    arm_error = np.linalg.norm(stages["aligned"].joints[2] - truth[2], axis=1)
    assert arm_error.max() < 0.03, "the swapped arms of frame 2 were not put back"
    final = stages["final"].joints
    assert np.isfinite(final).all()
    filled = np.linalg.norm(final[5] - truth[5], axis=1)
    assert filled.mean() < 0.03, f"filled frame 5 is {filled.mean():.3f} m off"
    assert stages["final"].confidence[5].max() == 0.0  # filled, not measured


def test_sequence_task_keeps_a_lost_index_as_a_gap(bodies) -> None:
    _, truth = bodies
    outcomes = [o for o in _outcomes_from(truth, failed=set()) if o.index != 4]

    stages = sequence_task(outcomes, FPS, PipelineParams())

    final = stages["final"]
    assert list(final.frame_indices) == list(range(8))  # still 1/fps apart
    assert final.problems == ((4, f"lost: {LOST_FRAME}"),)
    assert np.isnan(stages["initial"].joints[4]).all()
    filled = np.linalg.norm(final.joints[4] - truth[4], axis=1)
    assert filled.mean() < 0.03, f"lost frame 4 filled {filled.mean():.3f} m off"
    # its neighbours keep their own poses: nothing shifted into the gap
    assert np.abs(final.joints[5] - truth[5]).max() < 0.01


def test_sequence_task_without_any_skeleton_says_why() -> None:
    outcomes = [
        FrameOutcome.failure(k, "read", "empty_frame_set: no images", {}, "") for k in (0, 1)
    ]
    with pytest.raises(ValueError, match="no frame produced a skeleton.*empty_frame_set"):
        sequence_task(outcomes, FPS, PipelineParams())
