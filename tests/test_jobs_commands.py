"""The CLI's job functions: ``stc skeleton``, ``stc reconstruct``, ``stc process``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from stc_service.export.skeleton_json import read_skeleton
from stc_service.jobs.commands import format_summary, skeleton_command, work_dir_for
from stc_service.jobs.errors import JobInputError
from tests.test_jobs_helpers import FPS, body_sequence, write_mesh_folder


def test_skeleton_command_on_a_y_up_centimetre_sequence(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    meshes, truth = body_sequence(4)
    write_mesh_folder(tmp_path / "meshes", meshes, units="cm", up="y")
    out = tmp_path / "result" / "skeleton.json"
    summary = skeleton_command(
        tmp_path / "meshes", FPS, "y", "cm", out, progress=True, workers=1, scheduler=""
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
        skeleton_command(tmp_path / "nope", FPS, "z", "m", tmp_path / "s.json", False)
    (tmp_path / "empty").mkdir()
    with pytest.raises(JobInputError, match="no .ply or .obj"):
        skeleton_command(tmp_path / "empty", FPS, "z", "m", tmp_path / "s.json", False)
    with pytest.raises(JobInputError, match="units must be one of"):
        skeleton_command(tmp_path / "empty", FPS, "z", "inch", tmp_path / "s.json", False)  # type: ignore[arg-type]
    with pytest.raises(JobInputError, match="fps must be > 0"):
        skeleton_command(tmp_path / "empty", 0.0, "z", "m", tmp_path / "s.json", False)
