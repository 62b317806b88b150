"""``stc calibrate`` end to end on simulated takes: film a take of a sector of the rig, calibrate
it, compare with the true calibration; bad input ends with a clear message and no rig YAML.

The 50-camera acceptance figures are in ``benchmarks/bench_calibration.py``.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from drivers.config import RigConfig, dump_rig, load_rig
from drivers.sim.layout import look_at
from stc_service.calibration.board import BoardSpec
from stc_service.calibration.commands import (
    CalibrateSummary,
    board_command,
    calibrate_command,
    convert_command,
    rig_show_command,
    take_command,
)
from stc_service.calibration.compare import aligned, compare_cameras
from stc_service.calibration.errors import CalibrationError
from stc_service.calibration.rigio import models_from_rig
from stc_service.calibration.sfm import KnownDistance
from tests.rigs import SIM_50

SECTOR = ("cam00", "cam12", "cam13", "cam25", "cam26", "cam39", "cam40", "cam49")


def _sector_rig_with_a_blind_camera() -> RigConfig:
    """Eight cameras on one side of the sim rig, plus one that looks out at the wall."""
    full = load_rig(SIM_50)
    cams = [full.camera(i) for i in SECTOR]
    eye = cams[1].center
    R, t = look_at(eye, eye + np.array([1.0, 0.3, 0.0]), up=(0.0, 0.0, 1.0))
    blind = cams[1].model_copy(
        update={"id": "blind", "serial": "SIM-BLIND", "R": tuple(map(tuple, R)), "t": tuple(t)}
    )
    return full.model_copy(update={"cameras": (*cams, blind), "name": "sim-sector"})


@pytest.fixture(scope="module")
def sector(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("calibration")
    dump_rig(_sector_rig_with_a_blind_camera(), root / "rig.yaml")
    take_command(
        root / "rig.yaml",
        root / "take",
        carried_poses=12,
        closeups_per_camera=2,
        closeup_cameras=SECTOR,
        seed=0,
    )
    return {"root": root, "rig": root / "rig.yaml", "take": root / "take"}


@pytest.fixture(scope="module")
def calibrated(sector: dict[str, Path]) -> CalibrateSummary:
    return calibrate_command(
        sector["take"],
        sector["root"] / "calibrated.yaml",
        allow_missing=True,
        report_path=sector["root"] / "report.json",
    )


def _truth(sector: dict[str, Path]) -> RigConfig:
    return load_rig(sector["rig"], render_scale=0.25)


def test_take_is_a_recorded_capture(sector: dict[str, Path]) -> None:
    take = sector["take"]
    meta = json.loads((take / "capture.json").read_text())
    assert meta["status"] == "complete" and meta["frame_count"] == 2 * 8 + 12 + 1
    assert len(list((take / "background").glob("*.png"))) == 9
    with Image.open(take / "frames" / "000000" / "cam00.png") as image:
        assert image.size == (512, 272)
    info = json.loads((take / "calibration_take.json").read_text())
    assert info["floor_frame"] == meta["frame_count"] - 1 and info["board"]["squares_x"] == 7


def test_charuco_calibration_recovers_the_true_rig(
    sector: dict[str, Path], calibrated: CalibrateSummary
) -> None:
    truth = models_from_rig(_truth(sector))
    estimated = models_from_rig(calibrated.rig)
    assert sorted(c.id for c in estimated) == sorted(SECTOR)
    direct = compare_cameras(estimated, truth)
    internal = compare_cameras(aligned(estimated, truth), truth)
    print(*direct.lines("sector, direct"), *internal.lines("sector, aligned"), sep="\n")
    assert calibrated.report.rms_px <= 0.5
    assert all(c.rms_px <= 0.5 for c in calibrated.report.calibrated)
    # the world frame hangs on one floor board seen from one side: a few mm
    assert direct.worst("centre_m") < 0.012
    assert internal.worst("centre_m") < 0.004
    assert direct.worst("rotation_deg") < 0.35
    assert direct.worst("focal_rel") < 0.005
    written = load_rig(calibrated.out)
    assert written == calibrated.rig
    assert written.camera("cam00").backend == "sim"


def test_a_camera_that_never_sees_the_board_is_reported_not_placed(
    sector: dict[str, Path], calibrated: CalibrateSummary
) -> None:
    report = {c.camera_id: c for c in calibrated.report.cameras}
    assert report["blind"].status == "failed" and report["blind"].sightings == 0
    assert "never saw the board" in report["blind"].reason
    assert "blind" not in load_rig(calibrated.out).camera_ids
    saved = json.loads((sector["root"] / "report.json").read_text())
    assert [c["camera_id"] for c in saved["cameras"] if c["status"] == "failed"] == ["blind"]
    assert any("NOT CALIBRATED blind" in line for line in calibrated.lines())


def test_without_allow_missing_nothing_is_written(sector: dict[str, Path]) -> None:
    out = sector["root"] / "strict.yaml"
    with pytest.raises(CalibrationError, match="blind: never saw the board.*no rig YAML written"):
        calibrate_command(sector["take"], out)
    assert not out.exists()


def _linked_copy(take: Path, into: Path) -> Path:
    """A copy of a take whose images are hard links (replace a file, never edit it)."""
    copy = into / "take"
    shutil.copytree(take, copy, copy_function=os.link)
    return copy


def test_a_corrupted_image_stops_the_calibration(sector: dict[str, Path], tmp_path: Path) -> None:
    take = _linked_copy(sector["take"], tmp_path)
    bad = take / "frames" / "000003" / "cam13.png"
    bad.unlink()
    bad.write_bytes(b"\x89PNG\r\n\x1a\n" + b"\x00" * 100)
    out = tmp_path / "rig.yaml"
    with pytest.raises(CalibrationError, match=r"corrupted image: .*000003/cam13\.png"):
        calibrate_command(take, out, allow_missing=True)
    assert not out.exists()


@pytest.mark.parametrize(
    ("board", "message"),
    [
        (BoardSpec(5, 4, 0.28, 0.21, "DICT_4X4_50"), "do not match the printed board"),
        (BoardSpec(7, 5, 0.28, 0.21, "DICT_5X5_100"), "no board found"),
    ],
)
def test_a_wrong_board_is_a_clear_error(
    sector: dict[str, Path], tmp_path: Path, board: BoardSpec, message: str
) -> None:
    out = tmp_path / "rig.yaml"
    with pytest.raises(CalibrationError, match=message):
        calibrate_command(sector["take"], out, board=board, allow_missing=True)
    assert not out.exists()


def test_too_few_frames_is_a_clear_error(sector: dict[str, Path], tmp_path: Path) -> None:
    take = _linked_copy(sector["take"], tmp_path)
    meta_path = take / "capture.json"
    meta = json.loads(meta_path.read_text())
    meta["frames"] = meta["frames"][:2]
    meta_path.unlink()
    meta_path.write_text(json.dumps(meta))
    out = tmp_path / "rig.yaml"
    with pytest.raises(CalibrationError, match="at least 3"):
        calibrate_command(take, out, floor_frame=1, allow_missing=True)
    assert not out.exists()


def test_too_few_views_of_a_camera_fails_that_camera(
    sector: dict[str, Path], tmp_path: Path
) -> None:
    take = _linked_copy(sector["take"], tmp_path)
    # keep cam40 only in its own close-ups and the floor frame: 3 sightings at most
    meta_path = take / "capture.json"
    meta = json.loads(meta_path.read_text())
    keep = {12, 13, meta["frame_count"] - 1}
    for entry in meta["frames"]:
        if entry["index"] not in keep:
            entry["timestamps_ns"].pop("cam40", None)
            entry["frame_ids"].pop("cam40", None)
    meta_path.unlink()
    meta_path.write_text(json.dumps(meta))
    out = tmp_path / "rig.yaml"
    with pytest.raises(CalibrationError, match=r"cam40: \d usable board sighting\(s\), needs 4"):
        calibrate_command(take, out)
    assert not out.exists()


def test_sfm_route_calibrates_a_textured_scene(sector: dict[str, Path], tmp_path: Path) -> None:
    take = tmp_path / "scene"
    take_command(sector["rig"], take, scene="sfm", seed=0)
    summary = calibrate_command(take, tmp_path / "sfm.yaml", method="sfm", allow_missing=True)
    truth = models_from_rig(_truth(sector))
    estimated = models_from_rig(summary.rig)
    assert set(SECTOR) - {c.id for c in estimated} <= {"cam00"}  # the low camera may drop out
    errors = compare_cameras(estimated, truth)
    print(*errors.lines("sector, sfm"), *summary.lines(), sep="\n")
    assert summary.report.method == "sfm" and summary.report.rms_px < 1.0
    assert errors.worst("centre_m") < 0.15
    assert errors.worst("rotation_deg") < 2.0
    assert errors.worst("focal_rel") < 0.05

    # a tape-measured distance between two cameras can set the scale instead of the board
    by_id = {c.id: c for c in truth}
    metres = float(np.linalg.norm(by_id["cam12"].center - by_id["cam26"].center))
    scaled = calibrate_command(
        take, tmp_path / "sfm-tape.yaml", method="sfm", allow_missing=True,
        known_distance=KnownDistance("cam12", "cam26", metres),
    )  # fmt: skip
    tape = {c.id: c for c in models_from_rig(scaled.rig)}
    assert np.linalg.norm(tape["cam12"].center - tape["cam26"].center) == pytest.approx(metres)
    assert compare_cameras(list(tape.values()), truth).worst("centre_m") < 0.15


def test_rig_show_summarises_and_draws_the_layout(
    calibrated: CalibrateSummary, tmp_path: Path
) -> None:
    shown = rig_show_command(calibrated.out, tmp_path / "layout.png")
    lines = shown.lines()
    assert lines[0].startswith("rig sim-sector: 8 cameras")
    assert sum(re.match(r"\s+cam\d\d ", line) is not None for line in lines) == 8
    with Image.open(tmp_path / "layout.png") as png:
        pixels = np.asarray(png.convert("L"))
    assert pixels.shape[0] > 400 and (pixels < 128).mean() > 0.005


def test_board_command_prints_a_pdf(tmp_path: Path) -> None:
    summary = board_command(tmp_path / "board.pdf", BoardSpec.from_cli("7x5", 80, 60))
    assert summary.path.read_bytes().startswith(b"%PDF")
    assert summary.page_mm == pytest.approx((590.0, 430.0))


def test_convert_command_round_trips_through_colmap(
    calibrated: CalibrateSummary, tmp_path: Path
) -> None:
    convert_command(calibrated.out, tmp_path / "colmap")
    back = convert_command(tmp_path / "colmap", tmp_path / "back.rig.yaml", template=calibrated.out)
    assert back.cameras == 8
    again = load_rig(tmp_path / "back.rig.yaml")
    for cam in calibrated.rig.cameras:
        other = again.camera(cam.id)
        np.testing.assert_allclose(other.K_array, cam.K_array, atol=1e-9)
        np.testing.assert_allclose(other.center, cam.center, atol=1e-9)
