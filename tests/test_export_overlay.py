"""stc overlay: the simulator's true skeleton projected into recorded camera images lands on
the person, and the PNG and MP4 files read back with OpenCV have the expected frames."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from drivers.config import load_rig
from drivers.replay.camera import read_image
from stc_service.cli import main
from stc_service.export.overlay import overlay_rows, project_joints
from stc_service.export.skeleton_json import read_skeleton
from stc_service.reconstruction.calib import CameraCalib
from tests.test_jobs_helpers import record_capture, small_rig

N_FRAMES = 3


@pytest.fixture(scope="module")
def capture(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("overlay") / "cap"
    record_capture(out, N_FRAMES, small_rig(n_cameras=3, scale=0.25))
    return out


def test_projected_true_joints_land_on_the_person(capture: Path) -> None:
    truth = read_skeleton(capture / "ground_truth.json")
    rig = load_rig(capture / "rig.yaml")
    on_body, seen = 0, 0
    for cam in rig.cameras:
        calib = CameraCalib(cam.id, cam.K_array, cam.dist_array, cam.R_array, cam.t_array,
                            cam.width, cam.height)  # fmt: skip
        background = read_image(capture / "background" / f"{cam.id}.png").astype(int)
        for row, index in enumerate(truth.frame_indices):
            image = read_image(capture / "frames" / f"{index:06d}" / f"{cam.id}.png").astype(int)
            assert image.shape[:2] == calib.shape
            body = np.abs(image - background).max(axis=2) > 12
            body = cv2.dilate(body.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
            projected = project_joints(calib, truth.joints[row])
            uv = np.round(projected.uv[projected.visible]).astype(int)
            on_body += int(body[uv[:, 1], uv[:, 0]].sum())
            seen += len(uv)
    share = on_body / seen
    print(f"projected true joints on the person's pixels: {share:.1%} of {seen}")
    assert seen >= 3 * N_FRAMES * 15 and share > 0.95


def test_overlay_png_and_mp4_from_the_command_line(capture: Path, tmp_path: Path) -> None:
    rig = load_rig(capture / "rig.yaml")
    cameras = [rig.cameras[0].id, rig.cameras[2].id]
    png = tmp_path / "overlay.png"
    argv = ["overlay", str(capture), "--cameras", ",".join(cameras), "-o", str(png)]
    assert main(argv) == 0
    image = cv2.imread(str(png))
    widths = sum(rig.cameras[k].width for k in (0, 2))
    assert image.shape[:2] == (N_FRAMES * rig.cameras[0].height, widths)
    truth = read_skeleton(capture / "ground_truth.json")
    (row,) = overlay_rows(capture, truth, cameras[:1], [int(truth.frame_indices[0])])
    raw = read_image(capture / "frames" / "000000" / f"{cameras[0]}.png")
    changed = np.abs(row.astype(int) - raw.astype(int)).max(axis=2) > 40
    assert changed.sum() > 200  # bones and joints drawn
    video = tmp_path / "overlay.mp4"
    assert main(["overlay", str(capture), "--cameras", cameras[0], "-o", str(video)]) == 0
    reader = cv2.VideoCapture(str(video))
    assert int(reader.get(cv2.CAP_PROP_FRAME_COUNT)) == N_FRAMES
    ok, first = reader.read()
    reader.release()
    assert ok and first.shape[:2] == (rig.cameras[0].height, rig.cameras[0].width)


def test_overlay_errors_are_one_line(
    capture: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = str(tmp_path / "x.png")
    assert main(["overlay", str(capture), "--cameras", "cam_nope", "-o", out]) == 2
    assert "cam_nope" in capsys.readouterr().err
    argv = ["overlay", str(capture), "--cameras", "cam00", "--frames", "99", "-o", out]
    assert main(argv) == 2
    assert "no frame 99" in capsys.readouterr().err
    assert main(["overlay", str(tmp_path), "--cameras", "cam00", "-o", out]) == 2
    assert not (tmp_path / "x.png").exists()
