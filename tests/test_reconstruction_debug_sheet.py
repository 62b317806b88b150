"""``stc reconstruct --debug DIR``: the contact sheet of a frame, read from a capture."""

from __future__ import annotations

from pathlib import Path

import cv2
import pytest

from stc_service.diagnostics import DiagnosticsError, write_debug_sheet
from tests.test_reconstruction_capture_io import capture  # noqa: F401  (the fixture)


def test_the_sheet_shows_every_view_and_says_what_the_hull_found(
    capture: Path,  # noqa: F811
    tmp_path: Path,
) -> None:
    sheet = write_debug_sheet(capture, tmp_path / "debug", frame=1)
    image = cv2.imread(str(sheet.path))
    assert sheet.path.name == "frame_000001_views.png" and image is not None
    # 14 of the 16 cameras have an image in frame 1: a 4 x 4 grid of 240-pixel tiles
    assert image.shape[1] == 4 * 240 and image.shape[0] >= 3 * 100
    assert "0 views miss the trunk" in sheet.verdict
    # the ball is red in every view: its silhouette tint and the hull's green outline
    assert (image[:, :, 1] > 200).sum() > 100 and (image[:, :, 2] > 150).sum() > 100


def test_a_bad_frame_or_folder_is_one_clear_error(capture: Path, tmp_path: Path) -> None:  # noqa: F811
    with pytest.raises(DiagnosticsError, match="the capture has frames 0..1"):
        write_debug_sheet(capture, tmp_path, frame=7)
    with pytest.raises(DiagnosticsError, match="rig.yaml"):
        write_debug_sheet(tmp_path, tmp_path / "out")
