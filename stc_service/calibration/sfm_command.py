"""``stc calibrate CAPTURE_DIR --method sfm``: the SfM route on a recorded take.

Every frame set of the take goes to pycolmap (the scene must be static); the board lying
on the floor in ``floor_frame`` sets the world frame and scale. With ``refine`` the
mapping starts from that rig's intrinsics (e.g. a ChArUco calibration).
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path

from drivers.config import load_rig
from stc_service.calibration.board import BoardSpec
from stc_service.calibration.camera_model import CameraModel
from stc_service.calibration.capture_io import CalibrationTakeFiles, map_views
from stc_service.calibration.charuco import CameraSlot
from stc_service.calibration.detect import BoardDetector, Sighting
from stc_service.calibration.errors import CalibrationError
from stc_service.calibration.report import CalibrationReport, CameraReport
from stc_service.calibration.rigio import models_from_rig
from stc_service.calibration.sfm import (
    SfmModel,
    SfmOptions,
    align_to_cameras,
    align_to_floor_board,
    reconstruct,
    to_world,
)
from stc_service.calibration.world import FloorPlacement, check_floor_frame


def run_sfm_take(
    take: CalibrationTakeFiles,
    slots: Sequence[CameraSlot],
    board: BoardSpec,
    floor_frame: int,
    floor: FloorPlacement,
    refine: Path | None = None,
    progress: Callable[[str, int, int], None] | None = None,
    options: SfmOptions | None = None,
) -> tuple[tuple[CameraModel, ...], CalibrationReport]:
    """Calibrated cameras (world frame) and the report."""
    options = options or SfmOptions(floor=floor)
    files: dict[str, list[Path]] = {}
    for frame in take.frames:
        for camera_id in take.views[frame]:
            path = take.image_path(frame, camera_id)
            if path is None:
                raise CalibrationError(f"frame {frame} lists camera {camera_id} but has no image")
            files.setdefault(camera_id, []).append(path)
    counts = {len(v) for v in files.values()}
    if len(counts) > 1:
        raise CalibrationError(
            "the SfM route needs every camera in every frame set; some views are missing"
        )
    initial = None
    if refine is not None:
        initial = {c.id: c for c in models_from_rig(load_rig(refine))}
    sizes = {s.id: (s.width, s.height) for s in slots}
    with tempfile.TemporaryDirectory(prefix="stc-sfm-") as scratch:
        if progress is not None:
            progress("sfm", 0, 1)
        model = reconstruct(files, sizes, Path(scratch), options, initial)
        if progress is not None:
            progress("sfm", 1, 1)
    detector = BoardDetector(board)
    floor_sightings: list[Sighting] = [
        d.sighting
        for d in map_views(
            take, lambda f, cid, image: detector.detect(image, cid, f), frames=(floor_frame,)
        )
        if d.sighting is not None
    ]
    if initial is not None:
        alignment = align_to_cameras(model.cameras, initial)
        how = f"world frame from {alignment.corners} camera centres of {refine}"
    else:
        alignment = align_to_floor_board(model.cameras, floor_sightings, board, floor)
        how = f"world frame from {alignment.corners} floor-board corners"
    world = to_world(model.cameras, alignment, options.known_distance)
    cameras = tuple(world[s.id] for s in slots if s.id in world)
    check_floor_frame(cameras, floor_frame)
    return cameras, _report(slots, model, floor_sightings, how, alignment.residual_m)


def _report(
    slots: Sequence[CameraSlot],
    model: SfmModel,
    floor_sightings: Sequence[Sighting],
    how: str,
    residual_m: float,
) -> CalibrationReport:
    rows = []
    squared, total = 0.0, 0
    for slot in slots:
        if slot.id in model.cameras:
            rms = model.rms_px[slot.id]
            seen = model.points_seen.get(slot.id, 0)
            rows.append(
                CameraReport(
                    slot.id, "calibrated", model.images[slot.id], model.images[slot.id], seen, rms
                )
            )
            if seen and math.isfinite(rms):
                squared += rms * rms * seen
                total += seen
        else:
            rows.append(
                CameraReport(
                    slot.id,
                    "failed",
                    0,
                    0,
                    0,
                    math.nan,
                    reason="SfM could not register its images (too few matches with the rest)",
                )
            )
    return CalibrationReport(
        method="sfm",
        cameras=tuple(rows),
        frames=max(model.images.values(), default=0),
        rms_px=math.sqrt(squared / total) if total else math.nan,
        floor_frame=None,
        floor_cameras=len({s.camera_id for s in floor_sightings}),
        notes=(
            f"{len(model.points)} scene points; {how}, fit residual {1000 * residual_m:.1f} mm",
        ),
    )
