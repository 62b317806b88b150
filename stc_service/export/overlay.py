"""The skeleton drawn over the camera images of a capture, through the rig's calibration.

How operators check a take: for chosen cameras and frames, each joint is projected with the
camera's full model (``CameraCalib.project``: K, distortion, R, t; rescaled when the images
were recorded at another resolution) and the bones drawn in the plot colours (left limbs
blue, right red, midline grey), joints as white dots. A frame is one row with the chosen
cameras side by side (scaled to a common height); a PNG stacks the frames' rows, an MP4 has
one video frame per frame. A joint missing in the skeleton, behind a camera or outside its
image is not drawn.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from drivers.config import RigConfigError, load_rig
from drivers.recording import CaptureFormatError, CaptureLayout, read_image
from stc_service.reconstruction.calib import CameraCalib
from stc_service.skeleton.joints import BONES, LEFT_ARM, LEFT_LEG, RIGHT_ARM, RIGHT_LEG
from stc_service.skeleton.sequence import SkeletonSequence

_LEFT = {int(j) for j in LEFT_ARM + LEFT_LEG}
_RIGHT = {int(j) for j in RIGHT_ARM + RIGHT_LEG}
LEFT_RGB, RIGHT_RGB, MIDLINE_RGB, JOINT_RGB = (
    (31, 119, 180),
    (214, 39, 40),
    (60, 60, 60),
    (
        255,
        255,
        255,
    ),
)


class OverlayError(ValueError):
    """A camera, frame or file the overlay cannot use; the message says which."""


@dataclass(frozen=True)
class ProjectedJoints:
    """uv : (20, 2) float pixels; visible : (20,) bool (found, in front, inside the image)."""

    uv: np.ndarray
    visible: np.ndarray


def project_joints(camera: CameraCalib, joints: np.ndarray) -> ProjectedJoints:
    """Project joints : (20, 3) world metres (NaN = missing) into the camera's image."""
    found = np.isfinite(joints).all(axis=1)
    projection = camera.project(np.where(found[:, None], joints, 0.0))
    return ProjectedJoints(projection.uv, projection.valid & found)


def _bone_rgb(child: int) -> tuple[int, int, int]:
    if child in _LEFT:
        return LEFT_RGB
    if child in _RIGHT:
        return RIGHT_RGB
    return MIDLINE_RGB


def draw_skeleton(image: np.ndarray, projected: ProjectedJoints) -> np.ndarray:
    """image : (H, W) or (H, W, 3) uint8 -> (H, W, 3) uint8 RGB with the skeleton drawn."""
    out = cv2.cvtColor(image, cv2.COLOR_GRAY2RGB) if image.ndim == 2 else image.copy()
    thickness = max(1, round(min(out.shape[:2]) / 150))
    points = np.round(projected.uv).astype(int)
    for parent, child in BONES:
        if projected.visible[parent] and projected.visible[child]:
            a, b = tuple(points[parent].tolist()), tuple(points[child].tolist())
            cv2.line(out, a, b, _bone_rgb(child), thickness, cv2.LINE_AA)
    for j in np.flatnonzero(projected.visible):
        cv2.circle(out, tuple(points[j].tolist()), thickness + 1, JOINT_RGB, -1, cv2.LINE_AA)
    return out


def _camera_image(capture_dir: Path, index: int, camera_id: str) -> np.ndarray:
    layout = CaptureLayout(capture_dir)
    path = layout.image_path(index, camera_id)
    if path is not None:
        try:
            return read_image(path)
        except CaptureFormatError as exc:
            raise OverlayError(str(exc)) from None
    raise OverlayError(
        f"frame {index}: camera {camera_id} has no image in {layout.frame_dir(index)}"
    )


def _fitted(camera: CameraCalib, image: np.ndarray) -> CameraCalib:
    height, width = image.shape[:2]
    return camera if (height, width) == camera.shape else camera.scaled(width / camera.width)


def overlay_rows(
    capture_dir: Path,
    sequence: SkeletonSequence,
    camera_ids: Sequence[str],
    frame_indices: Sequence[int],
) -> list[np.ndarray]:
    """One (H, W_total, 3) uint8 RGB row per frame index: the cameras side by side."""
    rig_path = Path(capture_dir) / "rig.yaml"
    if not rig_path.is_file():
        raise OverlayError(f"{capture_dir}: no rig.yaml; is this a capture directory?")
    try:
        rig = load_rig(rig_path)
    except RigConfigError as exc:
        raise OverlayError(str(exc)) from None
    calibs = {
        c.id: CameraCalib(c.id, c.K_array, c.dist_array, c.R_array, c.t_array, c.width, c.height)
        for c in rig.cameras
    }
    unknown = [c for c in camera_ids if c not in calibs]
    if unknown:
        raise OverlayError(
            f"camera {unknown[0]!r} is not in the rig; it has {', '.join(sorted(calibs)[:6])}, ..."
        )
    rows_of = {int(index): row for row, index in enumerate(sequence.frame_indices)}
    rows = []
    for index in frame_indices:
        if int(index) not in rows_of:
            raise OverlayError(f"the skeleton has no frame {index}")
        joints = sequence.joints[rows_of[int(index)]]
        views = []
        for camera_id in camera_ids:
            image = _camera_image(Path(capture_dir), int(index), camera_id)
            projected = project_joints(_fitted(calibs[camera_id], image), joints)
            views.append(draw_skeleton(image, projected))
        height = min(v.shape[0] for v in views)
        scaled = [
            v
            if v.shape[0] == height
            else cv2.resize(v, (round(v.shape[1] * height / v.shape[0]), height))
            for v in views
        ]
        rows.append(np.hstack(scaled))
    return rows


def write_overlay(rows: Sequence[np.ndarray], out: Path, fps: float) -> Path:
    """A PNG of the rows stacked (widths padded) or an MP4 with one row per video frame."""
    out = Path(out)
    suffix = out.suffix.lower()
    if not rows:
        raise OverlayError("no frame to draw")
    out.parent.mkdir(parents=True, exist_ok=True)
    width = max(r.shape[1] for r in rows)
    padded = [np.pad(r, ((0, 0), (0, width - r.shape[1]), (0, 0))) for r in rows]
    if suffix == ".png":
        tmp = out.with_name(f".{out.name}.tmp.png")
        if not cv2.imwrite(str(tmp), cv2.cvtColor(np.vstack(padded), cv2.COLOR_RGB2BGR)):
            raise OverlayError(f"{out}: could not encode the PNG")
        tmp.replace(out)
        return out
    if suffix != ".mp4":
        raise OverlayError(f"{out.name}: write a .png (frames stacked) or an .mp4 (a video)")
    height = padded[0].shape[0]
    even = [
        cv2.resize(r, (width + width % 2, height + height % 2)) if (width | height) % 2 else r
        for r in padded
    ]
    size = (even[0].shape[1], even[0].shape[0])
    tmp = out.with_name(f".{out.name}.tmp.mp4")
    writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter.fourcc(*"mp4v"), float(fps), size)
    if not writer.isOpened():
        raise OverlayError(f"{out}: OpenCV cannot write MP4 video here")
    try:
        for row in even:
            writer.write(cv2.cvtColor(row, cv2.COLOR_RGB2BGR))
    finally:
        writer.release()
    tmp.replace(out)
    return out


def overlay_command(
    capture_dir: Path,
    sequence: SkeletonSequence,
    camera_ids: Sequence[str],
    frame_indices: Sequence[int] | None,
    out: Path,
    count: int = 4,
) -> str:
    """``stc overlay``: draw and write; returns the line to print. Frames default to ``count``
    evenly spaced frames for a PNG, every frame of the skeleton for an MP4."""
    if not camera_ids:
        raise OverlayError("name at least one camera (--cameras cam00,cam25)")
    if frame_indices is None:
        indices = [int(i) for i in sequence.frame_indices]
        if Path(out).suffix.lower() != ".mp4" and len(indices) > count:
            picks = np.linspace(0, len(indices) - 1, count).round().astype(int)
            indices = [indices[k] for k in sorted(set(picks.tolist()))]
        frame_indices = indices
    rows = overlay_rows(Path(capture_dir), sequence, camera_ids, frame_indices)
    write_overlay(rows, Path(out), sequence.fps)
    return f"wrote {out} ({len(rows)} frames x {len(camera_ids)} cameras: {', '.join(camera_ids)})"
