"""OpenSim inverse kinematics on an exported take: ``stc export -o take.trc --opensim`` writes
the TRC, a model with a marker per joint centre and an IK setup; OpenSim's own
InverseKinematicsTool (what ``opensim-cmd run-tool`` runs) solves it, and its knee angles are
checked against the simulated take's true knee flexion."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import opensim
import pytest

from stc_service.cli import main
from stc_service.export.skeleton_json import write_skeleton
from stc_service.skeleton.joints import Joint
from tests.test_export_helpers import synthetic_take, with_holes

LEGS = (
    ("knee_angle_l", Joint.HIP_LEFT, Joint.KNEE_LEFT, Joint.ANKLE_LEFT),
    ("knee_angle_r", Joint.HIP_RIGHT, Joint.KNEE_RIGHT, Joint.ANKLE_RIGHT),
)


def read_mot(path: Path) -> dict[str, np.ndarray]:
    """Columns of an OpenSim .mot / .sto file (after 'endheader')."""
    lines = path.read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.strip() == "endheader") + 1
    names = lines[start].split("\t")
    values = np.array([[float(v) for v in line.split("\t")] for line in lines[start + 1 :]])
    return {name.strip(): values[:, k] for k, name in enumerate(names)}


def knee_flexion_degrees(joints: np.ndarray, hip: int, knee: int, ankle: int) -> np.ndarray:
    """(T,) angle between the thigh and the shank, degrees (0 = straight leg)."""
    thigh, shank = joints[:, knee] - joints[:, hip], joints[:, ankle] - joints[:, knee]
    cos = np.einsum("ti,ti->t", thigh, shank) / (
        np.linalg.norm(thigh, axis=1) * np.linalg.norm(shank, axis=1)
    )
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def test_opensim_ik_on_the_exported_take_gives_the_true_knee_angles(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)  # OpenSim writes its log into the working folder
    take = synthetic_take("walk_arm_raise", 30, np.random.default_rng(101))
    source = tmp_path / "take.json"
    write_skeleton(source, take)
    assert main(["export", str(source), "-o", str(tmp_path / "take.trc"), "--opensim"]) == 0
    model = opensim.Model(str(tmp_path / "take_model.osim"))
    model.initSystem()
    assert model.getMarkerSet().getSize() == 20
    assert opensim.InverseKinematicsTool(str(tmp_path / "take_ik_setup.xml")).run()
    motion = read_mot(tmp_path / "take_ik.mot")
    assert np.allclose(motion["time"], take.frame_indices / take.fps, atol=1e-6)
    for coordinate, hip, knee, ankle in LEGS:
        truth = knee_flexion_degrees(take.joints, hip, knee, ankle)
        error = np.abs(-motion[coordinate] - truth)
        print(f"{coordinate}: true flexion {truth.min():.1f}..{truth.max():.1f} deg, "
              f"IK error max {error.max():.3f} deg")  # fmt: skip
        assert truth.max() > 10.0  # the take bends the knee
        assert error.max() < 0.5
    errors = read_mot(next(tmp_path.glob("*marker_errors.sto")))
    assert errors["marker_error_max"].max() < 1e-3  # metres: the model fits every marker


def test_opensim_files_need_a_trc_export_and_complete_joints(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    take = synthetic_take("reach_hold", 6, np.random.default_rng(102))
    source = tmp_path / "take.json"
    write_skeleton(source, with_holes(take, "final", (2, Joint.HEAD)))
    assert main(["export", str(source), "-o", str(tmp_path / "a.bvh"), "--opensim"]) == 2
    assert "TRC" in capsys.readouterr().err
    keep = ["--gaps", "keep", "--opensim"]
    assert main(["export", str(source), "-o", str(tmp_path / "b.trc"), *keep]) == 2
    assert "--gaps fill" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["take.json"]
