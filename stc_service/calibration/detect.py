"""ChArUco detection in one image: marker decoding, corner interpolation, sub-pixel corners."""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import cv2
import numpy as np

from stc_service.calibration.board import BoardSpec

MIN_CORNERS = 6
"""A sighting with fewer corners says little about a pose (and nothing about a lens)."""


@dataclass(frozen=True, eq=False)
class Sighting:
    """The board as one camera saw it in one frame.

    corner_ids : (N,) int, ids into ``BoardSpec.corner_points()``
    corners : (N, 2) float64, pixels (OpenCV convention: pixel (row i, col j) centred on (j, i))
    marker_ids : (M,) int, decoded markers
    """

    camera_id: str
    frame_index: int
    corner_ids: np.ndarray
    corners: np.ndarray
    marker_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    @property
    def count(self) -> int:
        return len(self.corner_ids)


@dataclass(frozen=True)
class Detection:
    """What one image showed: a usable sighting or None, and decoded markers of another board.

    foreign_marker_ids : markers whose ids the board spec does not have (a wrong --board)
    """

    sighting: Sighting | None
    marker_count: int
    foreign_marker_ids: tuple[int, ...] = ()


class BoardDetector:
    """Finds one ChArUco board in images; safe to share between threads (each thread gets
    its own OpenCV detector)."""

    def __init__(self, spec: BoardSpec, min_corners: int = MIN_CORNERS) -> None:
        self.spec = spec
        self.min_corners = min_corners
        self._marker_limit = spec.marker_count
        self._local = threading.local()

    def _opencv(self) -> tuple[cv2.aruco.CharucoBoard, cv2.aruco.CharucoDetector]:
        made = getattr(self._local, "detector", None)
        if made is None:
            params = cv2.aruco.DetectorParameters()
            # tiny markers (a few pixels per bit at 512 px wide) need small threshold windows
            params.adaptiveThreshWinSizeMin = 3
            params.adaptiveThreshWinSizeStep = 4
            params.minMarkerPerimeterRate = 0.02
            charuco = cv2.aruco.CharucoParameters()
            charuco.tryRefineMarkers = True
            board = self.spec.cv_board()
            made = (board, cv2.aruco.CharucoDetector(board, charuco, params))
            self._local.detector = made
        return made

    def detect(self, image: np.ndarray, camera_id: str = "", frame_index: int = 0) -> Detection:
        """Detect the board in an image.

        image : (H, W) or (H, W, 3) uint8, RGB
        """
        board, detector = self._opencv()
        grey = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image
        corners, corner_ids, _, marker_ids = detector.detectBoard(grey)
        markers = np.zeros(0, np.int64) if marker_ids is None else marker_ids.ravel().astype(int)
        foreign = tuple(sorted({int(m) for m in markers if m >= self._marker_limit}))
        if corner_ids is None or len(corner_ids) < self.min_corners:
            return Detection(None, len(markers), foreign)
        ids = corner_ids.ravel().astype(np.int64)
        if board.checkCharucoCornersCollinear(corner_ids):
            return Detection(None, len(markers), foreign)  # a line of corners fixes no pose
        points = corners.reshape(-1, 2).astype(np.float64)
        order = np.argsort(ids)
        sighting = Sighting(camera_id, frame_index, ids[order], points[order], markers)
        return Detection(sighting, len(markers), foreign)
