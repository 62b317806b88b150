"""Chain the cameras through shared board sightings: a pose graph rooted at the floor board.

Nodes are cameras and board poses (frames); an edge is a sighting, the board's pose in
the camera from PnP. The floor frame's pose in the world is known (``world``), so a
shortest-path tree over reliable edges (Dijkstra) gives every connected camera and frame
a first world pose, which the bundle adjustment then refines.

A planar board seen small or nearly face-on has two PnP solutions that fit about equally
well (the flip ambiguity); such edges get a high cost so the tree avoids them.
"""

from __future__ import annotations

import heapq
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from stc_service.calibration.board import BoardSpec
from stc_service.calibration.camera_model import compose, invert, rotations
from stc_service.calibration.detect import Sighting

AMBIGUITY_RATIO = 2.0
"""IPPE's second solution must fit this many times worse for an edge to count as clear."""

Pose = tuple[np.ndarray, np.ndarray]
"""(R (3, 3), t (3,)) of a rigid transform x_a = R x_b + t."""


@dataclass(frozen=True, eq=False)
class BoardPose:
    """The board in one camera from one sighting (x_cam = R x_board + t) and its quality."""

    sighting: Sighting
    R: np.ndarray
    t: np.ndarray
    rms_px: float
    ambiguity: float
    """Reprojection error of the other planar solution over this one's (>= 1)."""

    @property
    def cost(self) -> float:
        """Edge weight: fewer corners, worse fit and flip ambiguity cost more."""
        cost = 1.0 + 8.0 / self.sighting.count + self.rms_px
        return cost + (25.0 if self.ambiguity < AMBIGUITY_RATIO else 0.0)


@dataclass(frozen=True, eq=False)
class PoseGraph:
    """First world poses: ``cameras`` id -> world->camera (R, t); ``frames`` frame index ->
    board->world (R, t); ``unreachable`` cameras whose sightings never link to the floor."""

    cameras: dict[str, Pose]
    frames: dict[int, Pose]
    unreachable: tuple[str, ...]


def board_pose(
    sighting: Sighting, spec: BoardSpec, K: np.ndarray, dist: np.ndarray
) -> BoardPose | None:
    """The board's pose in the camera by IPPE (both planar solutions compared)."""
    object_points = spec.corner_points()[sighting.corner_ids]
    try:
        count, rvecs, tvecs, errors = cv2.solvePnPGeneric(
            object_points, sighting.corners, K, dist, flags=cv2.SOLVEPNP_IPPE
        )
    except cv2.error:
        return None
    if count == 0:
        return None
    errors = np.asarray(errors, dtype=np.float64).ravel()
    best = int(np.argmin(errors))
    other = errors[1 - best] if count > 1 else np.inf
    ambiguity = float(other / max(errors[best], 1e-9))
    R = rotations(np.asarray(rvecs[best]).reshape(1, 3))[0]
    t = np.asarray(tvecs[best], dtype=np.float64).ravel()
    if t[2] <= 0:
        return None
    return BoardPose(sighting, R, t, float(errors[best]), ambiguity)


def build_pose_graph(
    board_poses: Mapping[str, Sequence[BoardPose]],
    floor_frame: int,
    world_from_floor_board: Pose,
) -> PoseGraph:
    """Dijkstra from the floor frame over camera/frame nodes.

    board_poses : camera id -> its sightings' board poses
    """
    # nodes: a camera by its id (str), a frame by its index (int)
    edges: dict[str | int, list[tuple[str | int, BoardPose]]] = {}
    for camera_id, poses in board_poses.items():
        for pose in poses:
            edges.setdefault(camera_id, []).append((pose.sighting.frame_index, pose))
            edges.setdefault(pose.sighting.frame_index, []).append((camera_id, pose))

    cameras: dict[str, Pose] = {}
    frames: dict[int, Pose] = {floor_frame: world_from_floor_board}
    best: dict[str | int, float] = {floor_frame: 0.0}
    queue: list[tuple[float, int, str | int, BoardPose | None]] = [(0.0, 0, floor_frame, None)]
    done: set[str | int] = set()
    pushed = 1
    while queue:
        cost, _, node, via = heapq.heappop(queue)
        if node in done:
            continue
        done.add(node)
        if via is not None and isinstance(node, str):
            # camera <- world = (camera <- board) o (board <- world)
            R_wb, t_wb = frames[via.sighting.frame_index]
            cameras[node] = compose(via.R, via.t, *invert(R_wb, t_wb))
        elif via is not None and isinstance(node, int):
            # world <- board = (world <- camera) o (camera <- board)
            R_cw, t_cw = cameras[via.sighting.camera_id]
            frames[node] = compose(*invert(R_cw, t_cw), via.R, via.t)
        for neighbour, pose in edges.get(node, []):
            total = cost + pose.cost
            if neighbour not in done and total < best.get(neighbour, np.inf):
                best[neighbour] = total
                heapq.heappush(queue, (total, pushed, neighbour, pose))
                pushed += 1
    unreachable = tuple(sorted(c for c in board_poses if c not in cameras))
    return PoseGraph(cameras, frames, unreachable)
