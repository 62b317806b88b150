"""What the ``stc calibrate`` and ``stc rig show`` commands run; each returns a typed summary.

- :func:`board_command` — print a ChArUco board (``stc calibrate board -o board.pdf``)
- :func:`take_command` — the simulated rig films a calibration take (``stc calibrate take``)
- :func:`calibrate_command` — calibrate a rig from a take (``stc calibrate CAPTURE_DIR``)
- :func:`rig_show_command` — summarise a rig and draw its layout (``stc rig show``)
- :func:`convert_command` — convert between rig YAML, COLMAP, OpenCV and Pose2Sim files

Failures the user can fix raise :class:`CalibrationError` (message printed by the CLI);
``calibrate_command`` writes the rig YAML only once everything has succeeded.
"""

from __future__ import annotations

import math
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from drivers.config import RigConfig, RigConfigError, dump_rig, load_rig
from stc_service.calibration.board import BoardSpec, write_board
from stc_service.calibration.capture_io import (
    CalibrationTakeFiles,
    TakeInfo,
    map_views,
    open_take,
    read_take_info,
    write_take_info,
)
from stc_service.calibration.charuco import CameraSlot, CharucoOptions, calibrate_charuco
from stc_service.calibration.detect import BoardDetector, Detection, Sighting
from stc_service.calibration.errors import CalibrationError
from stc_service.calibration.layout import draw_layout, rig_summary
from stc_service.calibration.report import CalibrationReport, format_report
from stc_service.calibration.rigio import rig_with_cameras
from stc_service.calibration.sfm import KnownDistance
from stc_service.calibration.world import FloorPlacement

SIM_TAKE_BOARD = BoardSpec(
    squares_x=7, squares_y=5, square_m=0.28, marker_m=0.21, dictionary="DICT_4X4_50"
)
"""The board the simulated takes use: big enough to decode at 512x272 across the volume."""
MIN_FRAMES = 3
Method = Literal["charuco", "sfm"]
Progress = Callable[[str, int, int], None]
"""progress(stage, done, total)"""


# --- stc calibrate board --------------------------------------------------------------
@dataclass(frozen=True)
class BoardSummary:
    path: Path
    board: BoardSpec
    page_mm: tuple[float, float]

    def lines(self) -> list[str]:
        return [
            f"wrote {self.path}: {self.board.describe()}, page "
            f"{self.page_mm[0]:.0f} x {self.page_mm[1]:.0f} mm (print at 100 %)"
        ]


def board_command(
    out: Path, board: BoardSpec | None = None, dpi: int = 300, margin_mm: float = 15.0
) -> BoardSummary:
    board = board or BoardSpec()
    path = write_board(board, Path(out), dpi=dpi, margin_mm=margin_mm)
    width, height = board.size_m
    return BoardSummary(path, board, (width * 1000 + 2 * margin_mm, height * 1000 + 2 * margin_mm))


# --- stc calibrate take ---------------------------------------------------------------
@dataclass(frozen=True)
class TakeSummary:
    out_dir: Path
    scene: str
    frames: int
    cameras: int
    floor_frame: int
    board: BoardSpec
    seconds: float

    def lines(self) -> list[str]:
        return [
            f"wrote calibration take {self.out_dir}: {self.scene} scene, {self.frames} frames x "
            f"{self.cameras} cameras, floor frame {self.floor_frame}, {self.board.describe()} "
            f"({self.seconds:.0f} s)"
        ]


def take_command(
    rig_path: Path,
    out: Path,
    *,
    scale: float = 0.25,
    scene: Literal["board", "sfm"] = "board",
    board: BoardSpec | None = None,
    carried_poses: int = 40,
    closeups_per_camera: int = 2,
    closeup_cameras: tuple[str, ...] | None = None,
    seed: int = 0,
    noise_sigma: float = 2.0,
    supersampling: int = 1,
    overwrite: bool = False,
    progress: Progress | None = None,
) -> TakeSummary:
    """Film a calibration take on the simulated rig and write it as a recorded capture
    (frames/, background/, rig.yaml with the true calibration, capture.json) plus
    ``calibration_take.json``. Only the rig's ``sim`` cameras film."""
    from drivers.base import Frame
    from drivers.rig import FrameSet
    from drivers.sim.calibration_take import (
        BoardTake,
        PrintedTarget,
        TakeOptions,
        TexturedSceneTake,
    )
    from stc_service.capture.writer import CaptureExistsError, CaptureWriter

    start = time.perf_counter()
    try:
        rig = load_rig(rig_path, render_scale=scale)
    except RigConfigError as exc:
        raise CalibrationError(str(exc)) from None
    sim = tuple(c for c in rig.cameras if c.backend == "sim")
    if not sim:
        raise CalibrationError(f"{rig_path}: no sim cameras; a calibration take is simulated")
    rig = rig.model_copy(update={"cameras": sim})
    board = board or SIM_TAKE_BOARD
    target = PrintedTarget(board.image(px_per_m=400.0), *board.size_m)
    options = TakeOptions(
        carried_poses=carried_poses,
        closeups_per_camera=closeups_per_camera,
        closeup_cameras=closeup_cameras,
        seed=seed,
        noise_sigma=noise_sigma,
        supersampling=supersampling,
    )
    take: BoardTake | TexturedSceneTake = (
        BoardTake(rig, target, options)
        if scene == "board"
        else TexturedSceneTake(rig, target, options)
    )
    fps = rig.trigger.fps
    try:
        writer = CaptureWriter(
            Path(out),
            rig,
            fps=fps,
            frames_planned=take.frame_count,
            action=f"calibration-{scene}",
            source="sim calibration take",
            overwrite=overwrite,
        )
    except CaptureExistsError as exc:
        raise CalibrationError(str(exc)) from None
    writer.write_backgrounds(take.clean_plates())
    period_ns = round(1e9 / fps)
    for k, images in take.frames():
        frames = {
            cid: Frame(
                image=img, camera_id=cid, frame_id=k, trigger_index=k, timestamp_ns=k * period_ns
            )
            for cid, img in images.items()
        }
        writer.write_frame_set(FrameSet(k, frames, (), 0, True))
        if progress is not None:
            progress("take", k + 1, take.frame_count)
    writer.finish("complete")
    floor = FloorPlacement(
        center_xy=options.floor_center_xy,
        yaw_deg=options.floor_yaw_deg,
        thickness_m=target.thickness_m,
    )
    write_take_info(Path(out), TakeInfo(board, take.floor_frame, floor, scene))
    return TakeSummary(
        Path(out),
        scene,
        take.frame_count,
        len(sim),
        take.floor_frame,
        board,
        time.perf_counter() - start,
    )


# --- stc calibrate CAPTURE_DIR -------------------------------------------------------
@dataclass(frozen=True)
class CalibrateSummary:
    """out : the rig YAML written; report : per camera RMS, sightings, failures."""

    out: Path
    method: Method
    report: CalibrationReport
    rig: RigConfig
    seconds: float

    def lines(self) -> list[str]:
        return [*format_report(self.report), f"wrote {self.out} ({self.seconds:.0f} s)"]


@dataclass(frozen=True)
class _Detections:
    sightings: list[Sighting]
    images: int
    with_markers: int
    foreign: set[int]


def detect_take(
    take: CalibrationTakeFiles, board: BoardSpec, progress: Progress | None = None
) -> _Detections:
    """Detect the board in every view of a take."""
    detector = BoardDetector(board)
    total = sum(len(v) for v in take.views.values())
    done = [0]

    def tick() -> None:
        done[0] += 1
        if progress is not None:
            progress("detect", done[0], total)

    results: list[Detection] = map_views(
        take, lambda f, cid, image: detector.detect(image, cid, f), on_done=tick
    )
    foreign: set[int] = set()
    for r in results:
        foreign.update(r.foreign_marker_ids)
    return _Detections(
        [r.sighting for r in results if r.sighting is not None],
        len(results),
        sum(r.marker_count > 0 for r in results),
        foreign,
    )


def _check_detections(found: _Detections, board: BoardSpec) -> None:
    if found.foreign and len(found.foreign) >= 2:
        ids = sorted(found.foreign)
        raise CalibrationError(
            f"markers with ids {ids[:6]}{'...' if len(ids) > 6 else ''} were seen, but a "
            f"{board.squares_x}x{board.squares_y} board has ids 0..{board.marker_count - 1}: "
            "the --board options do not match the printed board"
        )
    if not found.sightings:
        if found.with_markers:
            raise CalibrationError(
                f"markers were decoded in {found.with_markers} of {found.images} images but no "
                f"ChArUco corners: check --squares and --legacy-pattern against the board "
                f"({board.describe()})"
            )
        raise CalibrationError(
            f"no board found in any of {found.images} images; check --dict and --squares "
            f"({board.describe()}) and that the take shows the board"
        )


def calibrate_command(
    capture_dir: Path,
    out: Path,
    *,
    board: BoardSpec | None = None,
    method: Method = "charuco",
    floor_frame: int | None = None,
    floor: FloorPlacement | None = None,
    allow_missing: bool = False,
    refine: Path | None = None,
    known_distance: KnownDistance | None = None,
    report_path: Path | None = None,
    progress: Progress | None = None,
) -> CalibrateSummary:
    """Calibrate the rig of a recorded calibration take and write ``out`` (rig YAML).

    board / floor_frame / floor : default to what ``calibration_take.json`` records, else
    the CLI's default board, the take's last frame and the board centred at the origin.
    allow_missing : write the cameras that could be calibrated even if some could not
    (they are listed in the report); otherwise any failure raises and nothing is written.
    refine (sfm only) : a rig YAML whose lenses the SfM route holds while it places the
    cameras, keeping that rig's world frame.
    known_distance (sfm only) : two cameras' centre distance, for the scale.
    """
    start = time.perf_counter()
    take = open_take(Path(capture_dir))
    info = read_take_info(take.root)
    board = board or info.board or BoardSpec()
    if floor_frame is None:
        floor_frame = info.floor_frame if info.floor_frame is not None else take.frames[-1]
    if floor_frame not in take.views:
        raise CalibrationError(f"floor frame {floor_frame} is not among the take's frames")
    floor = floor or info.floor or FloorPlacement()
    slots = [CameraSlot(c.id, c.width, c.height) for c in take.rig.cameras]

    if method == "charuco":
        if len(take.frames) < MIN_FRAMES:
            raise CalibrationError(
                f"{capture_dir}: {len(take.frames)} frame(s); a ChArUco take needs at least "
                f"{MIN_FRAMES} (the board in several places, then on the floor)"
            )
        found = detect_take(take, board, progress)
        _check_detections(found, board)
        result = calibrate_charuco(
            slots, found.sightings, board, floor_frame, CharucoOptions(floor=floor)
        )
        cameras, report = result.cameras, result.report
    elif method == "sfm":
        from stc_service.calibration.sfm import SfmOptions
        from stc_service.calibration.sfm_command import run_sfm_take

        options = SfmOptions(floor=floor, known_distance=known_distance)
        cameras, report = run_sfm_take(
            take, slots, board, floor_frame, floor, refine, progress, options
        )
    else:
        raise CalibrationError(f"unknown calibration method {method!r}; use charuco or sfm")

    if report.failed and not allow_missing:
        reasons = "; ".join(f"{c.camera_id}: {c.reason}" for c in report.failed)
        raise CalibrationError(
            f"{len(report.failed)} of {len(report.cameras)} cameras could not be calibrated "
            f"({reasons}); no rig YAML written. Fix the take, or pass --allow-missing to "
            "write the others"
        )
    rig = rig_with_cameras(take.rig, cameras)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if report_path is not None:
        _write_json(Path(report_path), report.to_dict())
    dump_rig(rig, out)
    return CalibrateSummary(out, method, report, rig, time.perf_counter() - start)


def _write_json(path: Path, payload: object) -> None:
    from stc_service.fileio import atomic_write_json

    def clean(value: object) -> object:
        if isinstance(value, float) and not math.isfinite(value):
            return None
        if isinstance(value, dict):
            return {k: clean(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [clean(v) for v in value]
        return value

    atomic_write_json(path, clean(payload))


# --- stc rig show ----------------------------------------------------------------------
@dataclass(frozen=True)
class RigShowSummary:
    rig: RigConfig
    summary: list[str]
    png: Path | None

    def lines(self) -> list[str]:
        return [*self.summary, *([f"wrote {self.png}"] if self.png else [])]


def rig_show_command(rig_path: Path, out_png: Path | None = None) -> RigShowSummary:
    """Summarise any rig or calibration file we can read, and draw its layout."""
    from stc_service.calibration.interchange import import_calibration

    rig = import_calibration(Path(rig_path))
    png = Path(out_png) if out_png is not None else None
    if png is not None:
        draw_layout(rig, png)
    return RigShowSummary(rig, rig_summary(rig), png)


# --- conversion ------------------------------------------------------------------------
@dataclass(frozen=True)
class ConvertSummary:
    source: Path
    target: Path
    cameras: int

    def lines(self) -> list[str]:
        return [f"wrote {self.target}: {self.cameras} cameras from {self.source}"]


def convert_command(
    source: Path, target: Path, template: Path | None = None, overwrite: bool = False
) -> ConvertSummary:
    """Read a calibration in one format and write it in another (formats from the paths:
    folder = COLMAP, .toml = Pose2Sim, .yaml/.yml/.json = OpenCV or our rig YAML when
    reading; ``target`` ending in ``.rig.yaml`` writes our rig YAML)."""
    from stc_service.calibration.interchange import export_calibration, import_calibration

    base = load_rig(template) if template is not None else None
    rig = import_calibration(Path(source), template=base)
    target = Path(target)
    if target.exists() and not overwrite:
        raise CalibrationError(f"{target} exists; pass overwrite to replace it")
    if target.is_dir() and overwrite:
        shutil.rmtree(target)
    export_calibration(rig, target, "rig" if target.name.endswith(".rig.yaml") else None)
    return ConvertSummary(Path(source), target, len(rig.cameras))


__all__ = [
    "SIM_TAKE_BOARD",
    "BoardSummary",
    "CalibrateSummary",
    "ConvertSummary",
    "RigShowSummary",
    "TakeSummary",
    "board_command",
    "calibrate_command",
    "convert_command",
    "rig_show_command",
    "take_command",
]
