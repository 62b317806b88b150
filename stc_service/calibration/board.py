"""The ChArUco board: its definition, geometry, and printing it to PDF or PNG.

Board frame (OpenCV's): origin at the board's top-left outer corner as printed, x along
the ``squares_x`` columns (right), y along the ``squares_y`` rows (down the page), z into
the board (away from a viewer of the printed face). The top-left square is black; the
white squares hold the markers, ids 0, 1, ... in row-major order.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from stc_service.calibration.errors import BoardSpecError

_SQUARES = re.compile(r"^\s*(\d+)\s*[xX]\s*(\d+)\s*$")
DEFAULT_DICTIONARY = "DICT_5X5_100"


@dataclass(frozen=True)
class BoardSpec:
    """A ChArUco board.

    squares_x, squares_y : squares along the board's x (columns) and y (rows), >= 3
    square_m : side of a chessboard square, metres, > 0
    marker_m : side of a marker, metres, in (0, square_m)
    dictionary : an OpenCV predefined dictionary name, e.g. ``DICT_5X5_100``
    legacy_pattern : boards made before OpenCV 4.6 (or calib.io's) with an even row count
    """

    squares_x: int = 7
    squares_y: int = 5
    square_m: float = 0.080
    marker_m: float = 0.060
    dictionary: str = DEFAULT_DICTIONARY
    legacy_pattern: bool = False

    def __post_init__(self) -> None:
        if self.squares_x < 3 or self.squares_y < 3:
            raise BoardSpecError(
                f"a ChArUco board needs at least 3x3 squares, got {self.squares_x}x{self.squares_y}"
            )
        if not 0 < self.marker_m < self.square_m:
            raise BoardSpecError(
                f"the marker ({self.marker_m * 1000:g} mm) must be smaller than the square "
                f"({self.square_m * 1000:g} mm) and > 0"
            )
        size = _dictionary_size(self.dictionary)
        if self.marker_count > size:
            raise BoardSpecError(
                f"a {self.squares_x}x{self.squares_y} board has {self.marker_count} markers but "
                f"{self.dictionary} only {size}; choose a larger dictionary (e.g. DICT_5X5_250)"
            )

    @classmethod
    def from_cli(
        cls,
        squares: str = "7x5",
        square_mm: float = 80.0,
        marker_mm: float = 60.0,
        dictionary: str = DEFAULT_DICTIONARY,
        legacy_pattern: bool = False,
    ) -> BoardSpec:
        """A board from the CLI's options (``--squares 7x5 --square-mm 80 ...``)."""
        match = _SQUARES.match(squares)
        if match is None:
            raise BoardSpecError(f"--squares {squares!r}: expected COLSxROWS, e.g. 7x5")
        return cls(
            squares_x=int(match.group(1)),
            squares_y=int(match.group(2)),
            square_m=square_mm / 1000.0,
            marker_m=marker_mm / 1000.0,
            dictionary=dictionary.upper(),
            legacy_pattern=legacy_pattern,
        )

    # --- geometry -------------------------------------------------------------------
    @property
    def marker_count(self) -> int:
        return (self.squares_x * self.squares_y) // 2

    @property
    def corner_count(self) -> int:
        """Inner chessboard corners, the points a detection returns."""
        return (self.squares_x - 1) * (self.squares_y - 1)

    @property
    def size_m(self) -> tuple[float, float]:
        """Width (x) and height (y) of the squares area, metres."""
        return self.squares_x * self.square_m, self.squares_y * self.square_m

    def corner_points(self) -> np.ndarray:
        """Inner corners in the board frame, by corner id: (corner_count, 3) float64, z = 0."""
        ids = np.arange(self.corner_count)
        cols = ids % (self.squares_x - 1) + 1
        rows = ids // (self.squares_x - 1) + 1
        return np.column_stack(
            [cols * self.square_m, rows * self.square_m, np.zeros(len(ids))]
        ).astype(np.float64)

    def describe(self) -> str:
        return (
            f"ChArUco {self.squares_x}x{self.squares_y}, square {self.square_m * 1000:g} mm, "
            f"marker {self.marker_m * 1000:g} mm, {self.dictionary}"
            + (", legacy pattern" if self.legacy_pattern else "")
        )

    # --- OpenCV objects ---------------------------------------------------------------
    def cv_dictionary(self) -> cv2.aruco.Dictionary:
        return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))

    def cv_board(self) -> cv2.aruco.CharucoBoard:
        board = cv2.aruco.CharucoBoard(
            (self.squares_x, self.squares_y), self.square_m, self.marker_m, self.cv_dictionary()
        )
        board.setLegacyPattern(self.legacy_pattern)
        return board

    def image(self, px_per_m: float) -> np.ndarray:
        """The squares area drawn at ``px_per_m``, no margin: (H, W) uint8, 0 black 255 white.

        Pixel (row i, col j) covers board points [j, j+1] x [i, i+1] / px_per_m.
        """
        width, height = self.size_m
        size = (round(width * px_per_m), round(height * px_per_m))
        return self.cv_board().generateImage(size, marginSize=0, borderBits=1)


def _dictionary_size(name: str) -> int:
    if not name.startswith("DICT_") or not hasattr(cv2.aruco, name):
        known = sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_"))
        raise BoardSpecError(f"unknown ArUco dictionary {name!r}; choose one of {', '.join(known)}")
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))
    return int(dictionary.bytesList.shape[0])


# --- printing -----------------------------------------------------------------------------
def _black_squares(spec: BoardSpec) -> list[tuple[int, int]]:
    """(col, row) of the black squares: every square that holds no marker."""
    board = spec.cv_board()
    with_marker = set()
    for corners in board.getObjPoints():
        centre = np.asarray(corners).reshape(-1, 3)[:, :2].mean(axis=0) / spec.square_m
        with_marker.add((int(centre[0]), int(centre[1])))
    return [
        (c, r)
        for r in range(spec.squares_y)
        for c in range(spec.squares_x)
        if (c, r) not in with_marker
    ]


def _marker_cells(spec: BoardSpec) -> list[tuple[float, float, float, np.ndarray]]:
    """Per marker: top-left x, y (m), cell size (m) and its bit image (n, n) bool, True black."""
    board = spec.cv_board()
    dictionary = spec.cv_dictionary()
    cells = dictionary.markerSize + 2  # one border cell each side
    out = []
    for marker_id, corners in zip(
        np.asarray(board.getIds()).ravel(), board.getObjPoints(), strict=True
    ):
        top_left = np.asarray(corners).reshape(-1, 3)[0]
        bits = cv2.aruco.generateImageMarker(dictionary, int(marker_id), cells, borderBits=1)
        out.append((float(top_left[0]), float(top_left[1]), spec.marker_m / cells, bits < 128))
    return out


def write_board(spec: BoardSpec, path: Path, dpi: int = 300, margin_mm: float = 15.0) -> Path:
    """Print the board to ``path``: ``.pdf`` (vector, page = board + margin, print at 100 %)
    or ``.png`` (``dpi`` pixels per inch, stored in the file). Returns the path written."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".pdf", ".png"):
        raise BoardSpecError(f"{path}: the board is printed to .pdf or .png, not {suffix!r}")
    if dpi < 50 or margin_mm < 0:
        raise BoardSpecError("dpi must be >= 50 and the margin >= 0")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{suffix}")
    if suffix == ".pdf":
        _write_pdf(spec, tmp, margin_mm / 1000.0)
    else:
        _write_png(spec, tmp, dpi, margin_mm / 1000.0)
    tmp.replace(path)
    return path


def _write_png(spec: BoardSpec, path: Path, dpi: int, margin_m: float) -> None:
    from PIL import Image

    px_per_m = dpi / 0.0254
    squares = spec.image(px_per_m)
    pad = round(margin_m * px_per_m)
    page = np.pad(squares, pad, constant_values=255)
    Image.fromarray(page).save(path, format="PNG", dpi=(dpi, dpi))


def _write_pdf(spec: BoardSpec, path: Path, margin_m: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    width, height = spec.size_m
    caption_m = 0.012 if margin_m >= 0.008 else 0.0
    page_w, page_h = width + 2 * margin_m, height + 2 * margin_m
    fig = Figure(figsize=(page_w / 0.0254, page_h / 0.0254))
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    ax.set_xlim(-margin_m, width + margin_m)
    ax.set_ylim(height + margin_m, -margin_m)  # board y runs down the page
    ax.set_axis_off()

    def black(x: float, y: float, w: float, h: float) -> Rectangle:
        return Rectangle((x, y), w, h, facecolor="black", edgecolor="none", linewidth=0)

    side = spec.square_m
    for col, row in _black_squares(spec):
        ax.add_patch(black(col * side, row * side, side, side))
    for x0, y0, cell, bits in _marker_cells(spec):
        for i, j in zip(*np.nonzero(bits), strict=True):
            ax.add_patch(black(x0 + j * cell, y0 + i * cell, cell, cell))
    if caption_m:
        ax.text(
            0.0,
            height + min(margin_m, 2 * caption_m) * 0.6,
            f"{spec.describe()} - print at 100 %, check one square measures "
            f"{spec.square_m * 1000:g} mm",
            fontsize=7,
            va="center",
            ha="left",
        )
    fig.savefig(path, format="pdf")
