"""The ChArUco board: its definition, geometry and printouts (PDF and PNG) are right."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image

from stc_service.calibration.board import BoardSpec, _black_squares, _marker_cells, write_board
from stc_service.calibration.detect import BoardDetector
from stc_service.calibration.errors import BoardSpecError


def test_board_spec_from_cli_options() -> None:
    spec = BoardSpec.from_cli("7x5", square_mm=80, marker_mm=60, dictionary="dict_5x5_100")
    assert (spec.squares_x, spec.squares_y) == (7, 5)
    assert spec.square_m == pytest.approx(0.08) and spec.marker_m == pytest.approx(0.06)
    assert spec.dictionary == "DICT_5X5_100"
    assert spec.corner_count == 24 and spec.marker_count == 17
    assert spec.size_m == pytest.approx((0.56, 0.40))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"squares_x": 2}, "at least 3x3"),
        ({"marker_m": 0.09}, "smaller than the square"),
        ({"dictionary": "DICT_NOPE"}, "unknown ArUco dictionary"),
        ({"squares_x": 12, "squares_y": 10, "dictionary": "DICT_4X4_50"}, "only 50"),
    ],
)
def test_impossible_boards_are_refused(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(BoardSpecError, match=message):
        BoardSpec(**kwargs)  # type: ignore[arg-type]


def test_bad_squares_option_says_the_format() -> None:
    with pytest.raises(BoardSpecError, match="COLSxROWS"):
        BoardSpec.from_cli("7 by 5")


def test_corner_points_are_opencvs_chessboard_corners() -> None:
    spec = BoardSpec(6, 4, 0.05, 0.035, "DICT_4X4_50")
    ours = spec.corner_points()
    opencv = np.asarray(spec.cv_board().getChessboardCorners(), dtype=np.float64)
    assert ours.shape == (15, 3)
    np.testing.assert_allclose(ours, opencv, atol=1e-6)


def test_png_printout_detects_every_corner_where_the_geometry_says(tmp_path: Path) -> None:
    spec = BoardSpec()  # the CLI default: 7x5, 80 mm squares, DICT_5X5_100
    dpi, margin_mm = 100, 20.0
    path = write_board(spec, tmp_path / "board.png", dpi=dpi, margin_mm=margin_mm)
    with Image.open(path) as png:
        assert png.info["dpi"] == pytest.approx((dpi, dpi), abs=0.01)
        page = np.asarray(png.convert("L"))
    px_per_m = dpi / 0.0254
    assert page.shape == (
        round(spec.size_m[1] * px_per_m) + 2 * round(0.02 * px_per_m),
        round(spec.size_m[0] * px_per_m) + 2 * round(0.02 * px_per_m),
    )
    detection = BoardDetector(spec).detect(page)
    assert detection.sighting is not None
    assert detection.sighting.count == spec.corner_count
    pad = round(margin_mm / 1000 * px_per_m)
    # a board point at x metres lies at pixel x * px_per_m - 0.5 (pixel centres at integers)
    expected = spec.corner_points()[detection.sighting.corner_ids, :2] * px_per_m - 0.5 + pad
    error = np.linalg.norm(detection.sighting.corners - expected, axis=1)
    assert error.max() < 0.6  # the squares are rounded to whole pixels at 100 dpi


def test_pdf_page_is_the_board_size_and_its_vector_layout_is_the_board(tmp_path: Path) -> None:
    spec = BoardSpec(5, 4, 0.06, 0.045, "DICT_4X4_50")
    margin_mm = 10.0
    path = write_board(spec, tmp_path / "board.pdf", margin_mm=margin_mm)
    data = path.read_bytes()
    assert data.startswith(b"%PDF")
    box = re.search(rb"/MediaBox\s*\[\s*0 0 ([\d.]+) ([\d.]+)\s*\]", data)
    assert box is not None
    points_per_m = 72 / 0.0254
    width_pt = (spec.size_m[0] + 2 * margin_mm / 1000) * points_per_m
    height_pt = (spec.size_m[1] + 2 * margin_mm / 1000) * points_per_m
    assert float(box.group(1)) == pytest.approx(width_pt, abs=0.5)
    assert float(box.group(2)) == pytest.approx(height_pt, abs=0.5)

    # paint the rectangles the PDF is drawn from and compare them with OpenCV's own board
    px_per_m = 2000.0
    painted = np.full(spec.image(px_per_m).shape, 255, np.uint8)

    def fill(x: float, y: float, w: float, h: float) -> None:
        c0, r0 = round(x * px_per_m), round(y * px_per_m)
        c1, r1 = round((x + w) * px_per_m), round((y + h) * px_per_m)
        painted[r0:r1, c0:c1] = 0

    for col, row in _black_squares(spec):
        fill(col * spec.square_m, row * spec.square_m, spec.square_m, spec.square_m)
    for x0, y0, cell, bits in _marker_cells(spec):
        for i, j in zip(*np.nonzero(bits), strict=True):
            fill(x0 + j * cell, y0 + i * cell, cell, cell)
    agree = np.mean(painted == spec.image(px_per_m))
    assert agree > 0.995


def test_board_image_of_another_layout_is_not_detected_as_this_board() -> None:
    printed = BoardSpec(7, 5, 0.04, 0.03, "DICT_4X4_50")
    assumed = BoardSpec(5, 4, 0.04, 0.03, "DICT_4X4_50")
    image = cv2.copyMakeBorder(
        printed.image(4000.0), 40, 40, 40, 40, cv2.BORDER_CONSTANT, value=255
    )
    detection = BoardDetector(assumed).detect(image)
    # markers 10..16 exist on the printed 7x5 board but not on a 5x4 one
    assert set(detection.foreign_marker_ids) == set(range(10, 17))
