"""The ``stc`` command.

Each sub-command parses its arguments here and calls one function of the package; a
failure the user can fix prints one line on stderr and exits with status 2.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from stc_service.settings import Settings
    from stc_service.skeleton.sequence import SkeletonSequence

REPO_ROOT = Path(__file__).resolve().parent.parent


class UserError(Exception):
    """A problem with the user's input: reported as one line, exit status 2."""


def default_rig_path() -> Path:
    """``STC_RIG`` if set, else the simulated 50-camera rig of this checkout."""
    env = os.environ.get("STC_RIG")
    return Path(env) if env else REPO_ROOT / "rig_config" / "sim-50.yaml"


def _out(text: str) -> None:
    sys.stdout.write(text + "\n")
    sys.stdout.flush()


# --- stc capture -------------------------------------------------------------------
def _add_capture(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "capture",
        help="record an action into a capture directory",
        description="Record a take on a rig into a recorded capture directory (DESIGN.md). "
        "On the simulated rig the action picks the motion; on a real rig it is a label.",
    )
    p.add_argument("--rig", type=Path, default=None, help="rig YAML (default: STC_RIG or sim-50)")
    p.add_argument("--action", default="arm-stretch", help="action (sim: arm-stretch|walk|squat)")
    length = p.add_mutually_exclusive_group()
    length.add_argument("--seconds", type=float, default=None, help="length of the take (s)")
    length.add_argument("--frames", type=int, default=None, help="length of the take (frames)")
    p.add_argument("--fps", type=float, default=None, help="trigger rate (default: the rig's)")
    p.add_argument("-o", "--out", type=Path, required=True, help="capture directory to write")
    p.add_argument("--notes", default="", help="free text kept in capture.json")
    p.add_argument("--scale", type=float, default=0.25, help="render scale of sim cameras")
    p.add_argument("--bvh", type=Path, default=None, help="sim: take the motion from a BVH file")
    p.add_argument("--start", type=float, default=0.0, help="sim: start time in the BVH (s)")
    p.add_argument("--body-shape", default="default", help="sim: body shape preset")
    p.add_argument("--seed", type=int, default=0, help="sim: seed of noise and faults")
    p.add_argument("--studio", default="default", help="sim: studio preset or seed")
    p.add_argument("--appearance", default="default", help="sim: clothing preset or seed")
    p.add_argument("--drop-rate", type=float, default=0.0, help="sim: fraction of lost frames")
    p.add_argument(
        "--disconnect",
        action="append",
        default=[],
        metavar="CAM@FRAME",
        help="sim: camera CAM disconnects at FRAME (repeatable)",
    )
    p.add_argument("--format", choices=("png", "npy"), default="png", help="image files")
    p.add_argument("--overwrite", action="store_true", help="replace an existing capture")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_capture)


def _parse_disconnects(items: Sequence[str]) -> dict[str, int]:
    out = {}
    for item in items:
        cam, sep, frame = item.partition("@")
        if not sep or not frame.isdigit():
            raise UserError(f"--disconnect {item!r}: expected CAM@FRAME, e.g. cam07@10")
        out[cam] = int(frame)
    return out


def _cmd_capture(args: argparse.Namespace) -> int:
    from drivers.config import RigConfigError, load_rig
    from drivers.registry import RigOptions
    from drivers.rig import Rig
    from drivers.sim.faults import FaultConfig
    from drivers.sim.scene import SimOptions
    from stc_service.capture.session import CaptureProgress, run_capture
    from stc_service.capture.writer import CaptureExistsError, CaptureWriter

    rig_path = args.rig or default_rig_path()
    try:
        rig_config = load_rig(rig_path, render_scale=args.scale)
    except RigConfigError as exc:
        raise UserError(str(exc)) from None
    fps = args.fps or rig_config.trigger.fps
    if fps <= 0:
        raise UserError("--fps must be > 0")
    if args.frames is not None:
        n_frames = args.frames
    else:
        n_frames = round((args.seconds if args.seconds is not None else 2.0) * fps)
    if n_frames < 1:
        raise UserError("the take must have at least one frame (--seconds or --frames)")
    if args.bvh is not None and not args.bvh.is_file():
        raise UserError(f"--bvh {args.bvh}: no such file")
    rig_config = rig_config.model_copy(
        update={"trigger": rig_config.trigger.model_copy(update={"fps": fps})}
    )
    try:
        faults = FaultConfig(
            drop_rate=args.drop_rate, disconnect_at=_parse_disconnects(args.disconnect)
        )
        sim = SimOptions(
            action=args.action,
            bvh=args.bvh,
            bvh_start_s=args.start,
            body_shape=args.body_shape,
            seed=args.seed,
            faults=faults,
            studio=args.studio,
            appearance=args.appearance,
        )
    except ValueError as exc:
        raise UserError(f"bad simulation option: {exc}") from None
    if sim.bvh is None and any(c.backend == "sim" for c in rig_config.cameras):
        from drivers.sim.actions import ACTIONS

        if sim.action not in ACTIONS:
            raise UserError(f"unknown action {sim.action!r}; the simulated rig knows {ACTIONS}")
    try:
        writer = CaptureWriter(
            args.out,
            rig_config,
            fps=fps,
            frames_planned=n_frames,
            action=args.action if args.bvh is None else f"bvh:{args.bvh.name}@{args.start}",
            notes=args.notes,
            source=",".join(sorted({c.backend for c in rig_config.cameras})),
            image_format=args.format,
            overwrite=args.overwrite,
        )
    except CaptureExistsError as exc:
        raise UserError(str(exc)) from None

    from tqdm import tqdm

    options = RigOptions(backend_options={"sim": sim})
    with (
        Rig.from_config(rig_config, options) as rig,
        tqdm(total=n_frames, unit="set", desc="capture", disable=args.no_progress) as bar,
    ):

        def progress(p: CaptureProgress) -> None:
            bar.update(1)
            if p.last_frame_set is not None and p.last_frame_set.missing:
                bar.set_postfix(missing=len(p.last_frame_set.missing))

        summary = run_capture(rig, writer, n_frames, fps, on_progress=progress)
    _out(
        f"capture {summary.status}: {summary.frames_written}/{summary.frames_planned} frame sets "
        f"({summary.complete_frame_sets} complete) from {len(rig_config.cameras)} cameras "
        f"in {summary.elapsed_s:.1f} s ({summary.frame_sets_per_s:.2f} sets/s) -> {args.out}"
    )
    if summary.missing_views:
        views = ", ".join(f"{c}: {n}" for c, n in sorted(summary.missing_views.items()))
        _out(f"missing views: {views}")
    if summary.flagged_frames:
        _out(f"frame sets flagged by the sync check: {list(summary.flagged_frames)}")
    return 0


# --- stc reconstruct / process / skeleton -------------------------------------------
def _add_workers(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=int, default=2, help="embedded Dask workers (default 2)")
    p.add_argument(
        "--scheduler", default=None, help="Dask scheduler tcp://host:port (default: embedded)"
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _add_pipeline(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("reconstruct", help="capture directory -> one body mesh (PLY) per frame")
    p.add_argument("capture_dir", type=Path)
    p.add_argument("-o", "--out", type=Path, required=True, help="mesh directory to write")
    p.add_argument("--debug", type=Path, default=None, help="also write a contact sheet here")
    p.add_argument("--debug-frame", type=int, default=None, help="its frame (default: middle)")
    _add_workers(p)
    p.set_defaults(func=_cmd_pipeline, target="reconstruct")

    p = sub.add_parser("process", help="capture directory -> skeleton JSON (the whole method)")
    p.add_argument("capture_dir", type=Path)
    p.add_argument("-o", "--out", type=Path, required=True, help="skeleton JSON (final stage)")
    p.add_argument("--plot", type=Path, default=None, help="also draw the skeleton to this PNG")
    _add_workers(p)
    p.set_defaults(func=_cmd_pipeline, target="process")

    p = sub.add_parser("skeleton", help="mesh sequence -> skeleton JSON")
    p.add_argument("mesh_dir", type=Path, help="directory of .ply/.obj meshes, one per frame")
    p.add_argument("--fps", type=float, required=True)
    p.add_argument("--up", choices=("z", "y"), default="z", help="up axis of the meshes")
    p.add_argument("--units", choices=("m", "dm", "cm", "mm"), default="m")
    p.add_argument("-o", "--out", type=Path, required=True, help="skeleton JSON (final stage)")
    _add_workers(p)
    p.set_defaults(func=_cmd_pipeline, target="skeleton")


def _cmd_pipeline(args: argparse.Namespace) -> int:
    from stc_service.jobs import commands
    from stc_service.jobs.cluster import ClusterUnavailableError
    from stc_service.jobs.errors import JobInputError

    if args.workers < 1:
        raise UserError("--workers must be >= 1")
    common = {"workers": args.workers, "scheduler": args.scheduler}
    progress = not args.no_progress
    if getattr(args, "debug", None) is not None:
        from stc_service.diagnostics import DiagnosticsError, write_debug_sheet

        try:
            sheet = write_debug_sheet(args.capture_dir, args.debug, args.debug_frame)
        except DiagnosticsError as exc:
            raise UserError(str(exc)) from None
        _out(f"contact sheet of frame {sheet.frame} -> {sheet.path}: {sheet.verdict}")
    try:
        if args.target == "reconstruct":
            summary = commands.reconstruct_command(
                args.capture_dir, args.out, progress=progress, **common
            )
        elif args.target == "process":
            summary = commands.process_command(
                args.capture_dir, args.out, progress=progress, **common
            )
        else:
            summary = commands.skeleton_command(
                args.mesh_dir, args.fps, args.up, args.units, args.out, progress, **common
            )
    except (JobInputError, ClusterUnavailableError) as exc:
        raise UserError(str(exc)) from None
    for line in commands.format_summary(summary, args.out):
        _out(line)
    if summary.ok and getattr(args, "plot", None):
        from stc_service.export.plot import plot_sequence

        plot_sequence(_read_skeleton_arg(args.out), args.plot)
        _out(f"  plot -> {args.plot}")
    return 0 if summary.ok else 1


# --- stc plot ----------------------------------------------------------------------
def _add_plot(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plot", help="draw selected frames of a skeleton JSON to a PNG")
    p.add_argument("skeleton", type=Path, help="skeleton JSON")
    p.add_argument("-o", "--out", type=Path, required=True, help="PNG to write")
    p.add_argument("--frames", type=int, nargs="*", default=None, help="frame positions")
    p.add_argument("--count", type=int, default=4, help="evenly spaced frames (default 4)")
    p.add_argument("--reference", type=Path, default=None, help="e.g. ground_truth.json, in grey")
    p.set_defaults(func=_cmd_plot)


def _cmd_plot(args: argparse.Namespace) -> int:
    from stc_service.export.plot import pick_frames, plot_sequence

    sequence = _read_skeleton_arg(args.skeleton)
    reference = _read_skeleton_arg(args.reference) if args.reference else None
    frames = args.frames or pick_frames(sequence.n_frames, args.count)
    bad = [f for f in frames if not 0 <= f < sequence.n_frames]
    if bad:
        raise UserError(f"frames {bad} are outside 0..{sequence.n_frames - 1}")
    try:
        plot_sequence(sequence, args.out, frames, reference=reference)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    _out(f"wrote {args.out} ({len(frames)} frames)")
    return 0


def _read_skeleton_arg(path: Path) -> SkeletonSequence:
    from stc_service.export.skeleton_json import read_skeleton
    from stc_service.skeleton.sequence import SkeletonFormatError

    try:
        return read_skeleton(path)
    except SkeletonFormatError as exc:
        raise UserError(str(exc)) from None


# --- stc eval ----------------------------------------------------------------------
def _add_eval(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "eval",
        help="compare a skeleton JSON with the ground truth",
        description="MPJPE, per-joint error, PCK@5cm/10cm, completeness, left/right swap "
        "rate and acceleration error, over the frames both files have.",
    )
    p.add_argument("pred", type=Path, help="predicted skeleton JSON")
    p.add_argument("gt", type=Path, help="ground-truth skeleton JSON (e.g. ground_truth.json)")
    p.add_argument("--json-out", type=Path, default=None, help="also write the figures here")
    p.set_defaults(func=_cmd_eval)


def _cmd_eval(args: argparse.Namespace) -> int:
    import json

    from stc_service.skeleton.metrics import evaluate, format_table

    pred, gt = _read_skeleton_arg(args.pred), _read_skeleton_arg(args.gt)
    common = np.intersect1d(pred.frame_indices, gt.frame_indices)
    if common.size == 0:
        raise UserError("the two skeletons share no frame index")
    pick_pred = np.searchsorted(pred.frame_indices, common)
    pick_gt = np.searchsorted(gt.frame_indices, common)
    report = evaluate(pred.joints[pick_pred], gt.joints[pick_gt], fps=pred.fps)
    doc = {"pred": str(args.pred), "gt": str(args.gt), "stage": pred.stage, **report.to_dict()}
    _out(format_table(report))
    _out(json.dumps(doc))
    if args.json_out:
        from stc_service.fileio import atomic_write_json

        atomic_write_json(args.json_out, doc)
    return 0


# --- stc export --------------------------------------------------------------------
def _add_export(sub: argparse._SubParsersAction) -> None:
    from stc_service.export.formats import FORMAT_NAMES

    p = sub.add_parser("export", help="convert a skeleton JSON to BVH, TRC, C3D, glTF or CSV")
    p.add_argument("skeleton", type=Path, help="skeleton JSON")
    p.add_argument("--format", required=True, choices=FORMAT_NAMES, help="output format")
    p.add_argument("-o", "--out", type=Path, required=True, help="file to write")
    p.set_defaults(func=_cmd_export)


def _cmd_export(args: argparse.Namespace) -> int:
    from stc_service.export.checks import ExportError
    from stc_service.export.formats import export_sequence
    from stc_service.fileio import atomic_write_bytes

    sequence = _read_skeleton_arg(args.skeleton)
    try:
        data = export_sequence(sequence, args.format)
    except ExportError as exc:
        raise UserError(str(exc)) from None
    atomic_write_bytes(args.out, data)
    _out(f"wrote {args.out} ({args.format}, {sequence.n_frames} frames, {len(data)} bytes)")
    return 0


# --- stc calibrate -------------------------------------------------------------------
def _add_calibrate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "calibrate",
        help="ChArUco / SfM rig calibration, boards and simulated calibration takes",
        description="stc calibrate board -o board.pdf|png: print a ChArUco board.  "
        "stc calibrate take --rig RIG -o DIR: film a calibration take on the simulated rig.  "
        "stc calibrate CAPTURE_DIR -o rig.yaml [--method charuco|sfm]: calibrate a take.",
    )
    p.add_argument("target", help="'board', 'take', or a recorded calibration take directory")
    p.add_argument("-o", "--out", type=Path, required=True)
    p.add_argument("--squares", default=None, help="board squares COLSxROWS (default 7x5)")
    p.add_argument("--square-mm", type=float, default=None, help="square side (default 80)")
    p.add_argument("--marker-mm", type=float, default=None, help="marker side (default 60)")
    p.add_argument("--dict", dest="dictionary", default=None, help="e.g. DICT_5X5_100")
    p.add_argument("--method", choices=("charuco", "sfm"), default="charuco")
    p.add_argument("--allow-missing", action="store_true", help="leave out unseen cameras")
    p.add_argument("--report", type=Path, default=None, help="write the per-camera report")
    p.add_argument("--rig", type=Path, default=None, help="take: the simulated rig")
    p.add_argument("--scale", type=float, default=0.25, help="take: render scale")
    p.add_argument("--scene", choices=("board", "sfm"), default="board", help="take: scene")
    p.add_argument("--seed", type=int, default=0, help="take: seed")
    p.add_argument("--overwrite", action="store_true")
    p.set_defaults(func=_cmd_calibrate)


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from stc_service.calibration import commands
    from stc_service.calibration.board import BoardSpec
    from stc_service.calibration.errors import CalibrationError

    try:
        board = None
        given = {
            k: v
            for k, v in {
                "squares": args.squares,
                "square_mm": args.square_mm,
                "marker_mm": args.marker_mm,
                "dictionary": args.dictionary,
            }.items()
            if v is not None
        }
        if given or args.target == "board":
            board = BoardSpec.from_cli(**given)
        summary: commands.BoardSummary | commands.TakeSummary | commands.CalibrateSummary
        if args.target == "board":
            summary = commands.board_command(args.out, board)
        elif args.target == "take":
            summary = commands.take_command(
                args.rig or default_rig_path(),
                args.out,
                scale=args.scale,
                scene=args.scene,
                board=board,
                seed=args.seed,
                overwrite=args.overwrite,
            )
        else:
            summary = commands.calibrate_command(
                Path(args.target),
                args.out,
                board=board,
                method=args.method,
                allow_missing=args.allow_missing,
                report_path=args.report,
            )
    except CalibrationError as exc:
        raise UserError(str(exc)) from None
    for line in summary.lines():
        _out(line)
    return 0


# --- stc serve / stc demo ------------------------------------------------------------
def _add_service(sub: argparse._SubParsersAction) -> None:
    for name, helptext in (
        ("serve", "run the REST API and the status page"),
        ("demo", "the main job: serve, record an action through POST /capture, fetch the skeleton"),
    ):
        p = sub.add_parser(name, help=helptext)
        p.add_argument("--rig", type=Path, default=None, help="rig YAML (default: STC_RIG, sim-50)")
        p.add_argument("--host", default=None, help="listen address (default 127.0.0.1)")
        p.add_argument("--port", type=int, default=None, help="port (default 8000)")
        p.add_argument("--data-dir", type=Path, default=None, help="store root (STC_DATA_DIR)")
        p.add_argument("--workers", type=int, default=None, help="embedded Dask workers")
        p.set_defaults(func=_cmd_serve if name == "serve" else _cmd_demo)
    p.add_argument("--action", default="arm-stretch")
    p.add_argument("--seconds", type=float, default=2.0)
    p.add_argument("--fps", type=float, default=15.0)
    p.add_argument("-o", "--out", type=Path, default=Path("out/demo"), help="results folder")
    p.add_argument("--exit", action="store_true", help="stop the service when done")


def _service_settings(args: argparse.Namespace, **extra: object) -> Settings:
    from pydantic import ValidationError

    from stc_service.settings import Settings

    overrides = {
        key: value
        for key, value in {
            "rig": args.rig,
            "host": args.host,
            "port": args.port,
            "data_dir": args.data_dir,
            "workers": args.workers,
            **extra,
        }.items()
        if value is not None
    }
    try:
        settings = Settings(**overrides)
    except ValidationError as exc:
        raise UserError(
            f"bad setting: {exc.errors()[0]['loc']}: {exc.errors()[0]['msg']}"
        ) from None
    if not Path(settings.rig).is_file():
        raise UserError(f"rig config {settings.rig} does not exist")
    return settings


def _cmd_serve(args: argparse.Namespace) -> int:
    from stc_service.api.app import serve

    serve(_service_settings(args))
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    import secrets

    from tqdm import tqdm

    from stc_service.demo import DemoError, DemoRequest, ServiceThread, run_demo

    data_dir = args.data_dir or args.out / "data"
    settings = _service_settings(args, data_dir=data_dir)
    if settings.api_token is None:
        settings = _service_settings(args, data_dir=data_dir, api_token=secrets.token_urlsafe(16))
    token = settings.api_token.get_secret_value() if settings.api_token else None
    service = ServiceThread(settings)
    _out(f"starting the service on {service.url} (rig {settings.rig}, data in {data_dir})")
    bars: dict[str, tqdm] = {}

    def progress(stage: str, done: int, total: int) -> None:
        bar = bars.get(stage)
        if bar is not None and bar.n == done and bar.total == max(total, 1):
            return
        if bar is None:
            bar = bars[stage] = tqdm(
                total=total, desc=f"{stage:>14}", unit="frame", position=len(bars)
            )
        bar.total = max(total, 1)
        bar.n = done
        bar.refresh()

    request = DemoRequest(action=args.action, seconds=args.seconds, fps=args.fps, out_dir=args.out)
    try:
        service.start()
        try:
            result = run_demo(service.url, request, token, on_progress=progress)
        finally:
            for bar in bars.values():
                bar.close()
        _out(
            f"sequence {result.sequence_id}: {result.status}, {result.frames} frames, "
            f"{result.elapsed_s:.0f} s from POST /capture to the final skeleton"
        )
        _out(f"  skeleton -> {result.skeleton_path}   plot -> {result.plot_path}")
        truth = args.out / "ground_truth.json"
        if truth.is_file() and result.skeleton_path is not None:
            from stc_service.skeleton.metrics import evaluate

            pred, gt = _read_skeleton_arg(result.skeleton_path), _read_skeleton_arg(truth)
            n = min(pred.n_frames, gt.n_frames)
            report = evaluate(pred.joints[:n], gt.joints[:n], fps=pred.fps)
            _out(
                f"  against the simulator's ground truth: MPJPE {100 * report.mpjpe:.2f} cm, "
                f"PCK@5cm {100 * report.pck_5cm:.1f}%, completeness "
                f"{100 * report.completeness:.0f}%, swaps {report.swap_rate_arms:.0%}/"
                f"{report.swap_rate_legs:.0%} (arms/legs)"
            )
        _out(f"status page: {service.url}/   (API token for POST/DELETE: {token})")
        if args.exit:
            return 0
        _out("serving until Ctrl-C")
        while service.thread.is_alive():
            service.thread.join(timeout=1.0)
        return 0
    except DemoError as exc:
        raise UserError(str(exc)) from None
    finally:
        service.stop()


# --- stc rig -----------------------------------------------------------------------
def _add_rig(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("rig", help="cameras and trigger devices")
    rig_sub = p.add_subparsers(dest="rig_command", required=True, metavar="RIG_COMMAND")
    ls = rig_sub.add_parser("list", help="enumerate the devices each backend sees")
    ls.add_argument(
        "--backend", action="append", default=None, help="only these backends (repeatable)"
    )
    ls.add_argument("--cti", type=Path, action="append", default=[], help="GenTL producer")
    ls.add_argument("--emulated", type=int, default=0, help="also list N emulated Basler cameras")
    ls.set_defaults(func=_cmd_rig_list)
    show = rig_sub.add_parser("show", help="summarise a calibration and draw the camera layout")
    show.add_argument("rig", type=Path, help="rig YAML, COLMAP folder, OpenCV file or TOML")
    show.add_argument("-o", "--out", type=Path, default=None, help="layout PNG")
    show.set_defaults(func=_cmd_rig_show)
    conv = rig_sub.add_parser("convert", help="convert a calibration between formats")
    conv.add_argument("source", type=Path)
    conv.add_argument("target", type=Path, help="folder = COLMAP, .toml, .yaml/.json, .rig.yaml")
    conv.add_argument("--template", type=Path, default=None, help="rig YAML for device fields")
    conv.add_argument("--overwrite", action="store_true")
    conv.set_defaults(func=_cmd_rig_convert)


def _print_calibration_summary(run: Callable[[], Any]) -> int:
    """Run a calibration command; its errors become one-line user errors."""
    from stc_service.calibration.errors import CalibrationError

    try:
        summary = run()
    except (CalibrationError, ValueError) as exc:
        raise UserError(str(exc)) from None
    for line in summary.lines():
        _out(line)
    return 0


def _cmd_rig_show(args: argparse.Namespace) -> int:
    from stc_service.calibration.commands import rig_show_command

    return _print_calibration_summary(lambda: rig_show_command(args.rig, args.out))


def _cmd_rig_convert(args: argparse.Namespace) -> int:
    from stc_service.calibration.commands import convert_command

    return _print_calibration_summary(
        lambda: convert_command(args.source, args.target, args.template, args.overwrite)
    )


def _cmd_rig_list(args: argparse.Namespace) -> int:
    from drivers.discovery import BACKEND_NAMES, DiscoveryOptions, scan_backends

    backends = args.backend or list(BACKEND_NAMES)
    unknown = sorted(set(backends) - set(BACKEND_NAMES))
    if unknown:
        raise UserError(f"unknown backend {unknown[0]!r}; choose from {', '.join(BACKEND_NAMES)}")
    options = DiscoveryOptions(gentl_cti=tuple(args.cti), pylon_emulated_cameras=args.emulated)
    for scan in scan_backends(backends, options):
        if scan.error:
            _out(f"{scan.backend}: unavailable: {scan.error}")
            continue
        _out(f"{scan.backend}: {len(scan.devices)} device(s)")
        for d in scan.devices:
            note = "" if d.accessible else "  (visible but not accessible)"
            _out(f"  {d.serial:<20} {d.model:<28} {d.transport:<10} {d.name}{note}")
    return 0


# --- entry point ---------------------------------------------------------------------
COMMANDS: tuple[Callable[[argparse._SubParsersAction], None], ...] = (
    _add_capture,
    _add_calibrate,
    _add_pipeline,
    _add_plot,
    _add_eval,
    _add_export,
    _add_rig,
    _add_service,
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="stc", description="STC Capture: markerless 20-joint skeletons from a camera rig"
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in COMMANDS:
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except UserError as exc:
        sys.stderr.write(f"stc {args.command}: error: {exc}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write(f"stc {args.command}: interrupted\n")
        return 130
    except BrokenPipeError:  # the reader (e.g. `| head`) went away
        return 0


if __name__ == "__main__":
    sys.exit(main())
