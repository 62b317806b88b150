"""stc eval, stc plot and stc export on skeleton JSON files, including their errors."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from stc_service.cli import main
from stc_service.export.skeleton_json import read_skeleton, write_skeleton
from stc_service.skeleton.sequence import SkeletonSequence
from tests.skeleton_synth import synth_motion


@dataclass(frozen=True)
class Files:
    """A true take's skeleton file, a prediction's (3 cm off, one hand missing), and the
    true joints : (40, 20, 3) float."""

    truth: Path
    prediction: Path
    joints: np.ndarray


@pytest.fixture()
def files(tmp_path: Path) -> Files:
    rng = np.random.default_rng(4)
    gt = synth_motion(40, 30.0, "jumping_jacks", rng)
    offset = np.zeros(3)
    offset[0] = 0.03  # every predicted joint 3 cm off along x
    pred = gt + offset
    pred[5, 7] = np.nan  # one missing hand
    gt_path, pred_path = tmp_path / "gt.json", tmp_path / "pred.json"
    write_skeleton(gt_path, SkeletonSequence.from_arrays(gt, 30.0, "truth"))
    write_skeleton(pred_path, SkeletonSequence.from_arrays(pred, 30.0, "initial"))
    return Files(gt_path, pred_path, gt)


def test_eval_reports_the_planted_error(
    files: Files, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    gt_path, pred_path = files.truth, files.prediction
    out_json = tmp_path / "figures.json"
    assert main(["eval", str(pred_path), str(gt_path), "--json-out", str(out_json)]) == 0
    printed = capsys.readouterr().out
    assert "MPJPE" in printed and "hand_left" in printed
    doc = json.loads(out_json.read_text())
    assert doc["mpjpe"] == pytest.approx(0.03, abs=1e-6)
    assert doc["completeness"] == pytest.approx(1 - 1 / (40 * 20))
    assert doc["pck_5cm"] == pytest.approx(doc["completeness"])
    assert doc["pck_10cm"] == pytest.approx(doc["completeness"])
    assert doc["swap_rate_arms"] == 0.0
    assert doc["accel_error"] == pytest.approx(0.0, abs=1e-6)


def test_plot_and_export_write_files(files: Files, tmp_path: Path) -> None:
    gt_path, gt = files.truth, files.joints
    png = tmp_path / "plot.png"
    assert main(["plot", str(gt_path), "-o", str(png), "--count", "3"]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    for fmt, suffix in (("bvh", "bvh"), ("csv", "csv"), ("trc", "trc"), ("c3d", "c3d")) + (
        ("gltf", "glb"),
        ("json", "json"),
    ):
        out = tmp_path / f"out.{suffix}"
        assert main(["export", str(gt_path), "--format", fmt, "-o", str(out)]) == 0
        assert out.stat().st_size > 1000
    again = read_skeleton(tmp_path / "out.json")
    assert np.allclose(again.joints, gt, atol=1e-6)


def test_skeleton_file_errors_exit_2(
    files: Files, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    gt_path, pred_path = files.truth, files.prediction
    bad = tmp_path / "bad.json"
    bad.write_text('{"joint_names": ["a"], "frames": []}')
    assert main(["eval", str(bad), str(gt_path)]) == 2
    assert "joint_names" in capsys.readouterr().err
    assert main(["plot", str(tmp_path / "missing.json"), "-o", str(tmp_path / "x.png")]) == 2
    assert "no such file" in capsys.readouterr().err
    # the prediction has a missing joint: BVH refuses it when told to refuse gaps
    refuse = ["--format", "bvh", "--gaps", "refuse", "-o", str(tmp_path / "p.bvh")]
    assert main(["export", str(pred_path), *refuse]) == 2
    assert not (tmp_path / "p.bvh").exists()
    assert main(["plot", str(gt_path), "-o", str(tmp_path / "y.png"), "--frames", "99"]) == 2


def test_calibrate_board_and_rig_show(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from tests.rigs import SIM_50

    board = tmp_path / "board.png"
    assert main(["calibrate", "board", "-o", str(board), "--squares", "5x4"]) == 0
    assert board.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    layout = tmp_path / "layout.png"
    assert main(["rig", "show", str(SIM_50), "-o", str(layout)]) == 0
    assert "50 cameras" in capsys.readouterr().out and layout.stat().st_size > 10_000
    assert main(["calibrate", str(tmp_path / "nothing"), "-o", str(tmp_path / "r.yaml")]) == 2
    assert "no such capture directory" in capsys.readouterr().err
    assert main(["calibrate", "board", "-o", str(board), "--squares", "7"]) == 2
    assert not (tmp_path / "r.yaml").exists()
