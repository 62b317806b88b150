"""The CLI's job functions: ``stc skeleton``, ``stc reconstruct``, ``stc process``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from stc_service.export.skeleton_json import read_skeleton
from stc_service.jobs.commands import (
    QueueRun,
    format_summary,
    process_command,
    reconstruct_command,
    skeleton_command,
    work_dir_for,
)
from stc_service.jobs.errors import JobInputError
from tests.test_jobs_helpers import (
    FAST,
    FPS,
    body_sequence,
    record_capture,
    small_rig,
    write_mesh_folder,
)

QUIET = QueueRun(workers=2, scheduler="", progress=False)  # an embedded cluster, no bar


def test_skeleton_command_on_a_y_up_centimetre_sequence(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    meshes, truth = body_sequence(4)
    write_mesh_folder(tmp_path / "meshes", meshes, units="cm", up="y")
    out = tmp_path / "result" / "skeleton.json"
    summary = skeleton_command(
        tmp_path / "meshes", FPS, "y", "cm", out, QueueRun(workers=1, scheduler="")
    )
    assert "skeleton" in capsys.readouterr().err  # the progress bar
    final = read_skeleton(out)
    assert final.stage == "final" and final.fps == FPS and final.n_frames == 4
    mpjpe = np.linalg.norm(final.joints - truth, axis=-1).mean()
    assert mpjpe < 0.03, f"MPJPE {mpjpe:.3f} m"
    work = work_dir_for(out)
    assert work == tmp_path / "result" / "skeleton.work"
    assert read_skeleton(work / "skeleton_initial.json").stage == "initial"
    lines = format_summary(summary, out)
    assert lines[0].startswith("meshes: 4/4 frames ok on 1 workers")
    assert lines[-1] == f"  -> {out}"


def test_skeleton_command_input_errors(tmp_path: Path) -> None:
    with pytest.raises(JobInputError, match="no such folder"):
        skeleton_command(tmp_path / "nope", FPS, "z", "m", tmp_path / "s.json", QUIET)
    (tmp_path / "empty").mkdir()
    with pytest.raises(JobInputError, match="no .ply or .obj"):
        skeleton_command(tmp_path / "empty", FPS, "z", "m", tmp_path / "s.json", QUIET)
    with pytest.raises(JobInputError, match="units must be one of"):
        skeleton_command(tmp_path / "empty", FPS, "z", "inch", tmp_path / "s.json", QUIET)  # type: ignore[arg-type]
    with pytest.raises(JobInputError, match="fps must be > 0"):
        skeleton_command(tmp_path / "empty", 0.0, "z", "m", tmp_path / "s.json", QUIET)


@pytest.fixture(scope="module")
def capture(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("capture") / "take"
    record_capture(root, 3, small_rig(n_cameras=8, scale=0.125))
    return root


def test_reconstruct_then_skeleton_matches_process(capture: Path, tmp_path: Path) -> None:
    truth = read_skeleton(capture / "ground_truth.json").joints
    mesh_dir = tmp_path / "meshes"
    rec = reconstruct_command(capture, mesh_dir, QUIET, params=FAST)
    assert rec.ok and [o.ok for o in rec.outcomes] == [True] * 3
    assert sorted(p.name for p in mesh_dir.glob("*.ply")) == [f"{k:06d}.ply" for k in range(3)]
    assert not list(mesh_dir.glob("skeleton_*.json"))  # meshes only

    from_meshes = tmp_path / "from_meshes.json"
    skeleton_command(mesh_dir, FPS, "z", "m", from_meshes, QUIET)
    from_images = tmp_path / "from_images.json"
    summary = process_command(capture, from_images, QUIET, params=FAST)
    assert summary.ok and summary.n_frames == 3

    a, b = read_skeleton(from_meshes).joints, read_skeleton(from_images).joints
    # the same meshes (PLY rounds to float32): the same skeleton
    assert np.abs(a - b).max() < 0.005
    mpjpe = np.linalg.norm(b - truth, axis=-1).mean()
    assert mpjpe < 0.10, f"MPJPE {mpjpe:.3f} m (8 cameras at 1/8 scale, coarse settings)"
    work = work_dir_for(from_images)
    assert sorted(p.name for p in (work / "meshes").iterdir()) == [f"{k:06d}.ply" for k in range(3)]


def test_commands_refuse_a_folder_that_is_not_a_capture(tmp_path: Path) -> None:
    with pytest.raises(JobInputError, match="not a recorded capture directory"):
        process_command(tmp_path, tmp_path / "s.json", QUIET)
    with pytest.raises(JobInputError, match="not a recorded capture directory"):
        reconstruct_command(tmp_path, tmp_path / "m", QUIET)
