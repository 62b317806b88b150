"""``stc plot``, ``stc overlay``, ``stc eval``, ``stc export``: reading, scoring, drawing and
converting skeleton files."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from stc_service.cli.common import UserError, out, read_skeleton_arg


def register_plot(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plot", help="draw selected frames of a skeleton JSON to a PNG")
    p.add_argument("skeleton", type=Path, help="skeleton JSON")
    p.add_argument("-o", "--out", type=Path, required=True, help="PNG to write")
    p.add_argument("--frames", type=int, nargs="*", default=None, help="frame positions")
    p.add_argument("--count", type=int, default=4, help="evenly spaced frames (default 4)")
    p.add_argument(
        "--reference", type=Path, default=None, help="e.g. ground_truth.json: dashed grey"
    )
    p.add_argument(
        "--timeseries",
        action="store_true",
        help="x, y, z, speed and confidence over the take instead of 3-D frames",
    )
    p.add_argument(
        "--joints",
        default=None,
        help="timeseries: joints to draw, e.g. hand_left,foot_right (default head, hands, feet)",
    )
    p.set_defaults(func=_cmd_plot)


def _cmd_plot(args: argparse.Namespace) -> int:
    from stc_service.export.plot import pick_frames, plot_sequence, save_figure
    from stc_service.export.timeseries import (
        DEFAULT_JOINTS,
        parse_joint_names,
        timeseries_figure,
    )

    _check_output(args.out)
    sequence = read_skeleton_arg(args.skeleton)
    reference = read_skeleton_arg(args.reference) if args.reference else None
    if args.timeseries:
        try:
            joints = parse_joint_names(args.joints) if args.joints else DEFAULT_JOINTS
            save_figure(timeseries_figure(sequence, joints, reference), args.out)
        except ValueError as exc:
            raise UserError(str(exc)) from None
        out(f"wrote {args.out} (time series of {len(joints)} joints)")
        return 0
    frames = args.frames or pick_frames(sequence.n_frames, args.count)
    bad = [f for f in frames if not 0 <= f < sequence.n_frames]
    if bad:
        raise UserError(f"frames {bad} are outside 0..{sequence.n_frames - 1}")
    try:
        plot_sequence(sequence, args.out, frames, reference=reference)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    out(f"wrote {args.out} ({len(frames)} frames)")
    return 0


def _check_output(path: Path, option: str = "-o") -> None:
    from stc_service.cli_errors import OutputPathError, check_output_file

    try:
        check_output_file(path, option)
    except OutputPathError as exc:
        raise UserError(str(exc)) from None


# --- stc overlay -------------------------------------------------------------------
def register_overlay(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "overlay", help="draw a skeleton over chosen camera views of a capture (PNG or MP4)"
    )
    p.add_argument("capture_dir", type=Path, help="recorded capture directory (has rig.yaml)")
    p.add_argument("--cameras", required=True, help="camera ids, comma-separated: cam00,cam25")
    p.add_argument(
        "--skeleton",
        type=Path,
        default=None,
        help="skeleton JSON to draw (default: the capture's ground_truth.json)",
    )
    p.add_argument(
        "--frames", type=int, nargs="*", default=None, help="frame indices (default: 4; MP4 all)"
    )
    p.add_argument("-o", "--out", type=Path, required=True, help="overlay .png or .mp4")
    p.set_defaults(func=_cmd_overlay)


def _cmd_overlay(args: argparse.Namespace) -> int:
    from stc_service.export.overlay import OverlayError, overlay_command

    _check_output(args.out)
    skeleton = args.skeleton or args.capture_dir / "ground_truth.json"
    sequence = read_skeleton_arg(skeleton)
    cameras = [c.strip() for c in args.cameras.split(",") if c.strip()]
    try:
        out(overlay_command(args.capture_dir, sequence, cameras, args.frames, args.out))
    except OverlayError as exc:
        raise UserError(str(exc)) from None
    return 0


# --- stc eval ----------------------------------------------------------------------
def register_eval(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "eval",
        help="compare a skeleton JSON with the ground truth",
        description="MPJPE, per-joint error, PCK@5cm/10cm, completeness, left/right swap "
        "rate and acceleration error, over the frames both files have.",
    )
    p.add_argument("pred", type=Path, help="predicted skeleton JSON")
    p.add_argument("gt", type=Path, help="ground-truth skeleton JSON (e.g. ground_truth.json)")
    p.add_argument("--json-out", type=Path, default=None, help="also write the figures here")
    p.add_argument(
        "--json", action="store_true", help="print the figures as one JSON line, not a table"
    )
    p.set_defaults(func=_cmd_eval)


def _cmd_eval(args: argparse.Namespace) -> int:
    import json

    from stc_service.skeleton.metrics import evaluate, format_table

    if args.json_out:
        _check_output(args.json_out, "--json-out")
    pred, gt = read_skeleton_arg(args.pred), read_skeleton_arg(args.gt)
    common = np.intersect1d(pred.frame_indices, gt.frame_indices)
    if common.size == 0:
        raise UserError("the two skeletons share no frame index")
    pick_pred = np.searchsorted(pred.frame_indices, common)
    pick_gt = np.searchsorted(gt.frame_indices, common)
    report = evaluate(pred.joints[pick_pred], gt.joints[pick_gt], fps=pred.fps)
    doc = {"pred": str(args.pred), "gt": str(args.gt), "stage": pred.stage, **report.to_dict()}
    out(json.dumps(doc) if args.json else format_table(report))
    if args.json_out:
        from stc_service.fileio import atomic_write_json

        atomic_write_json(args.json_out, doc)
    return 0


# --- stc export --------------------------------------------------------------------
def register_export(sub: argparse._SubParsersAction) -> None:
    from stc_service.export.formats import FORMAT_NAMES
    from stc_service.export.options import GAP_POLICIES, NAMING_PRESETS, REST_POSES

    p = sub.add_parser("export", help="convert a skeleton JSON to BVH, TRC, C3D, glTF or CSV")
    p.add_argument("skeleton", type=Path, help="skeleton JSON")
    p.add_argument(
        "--format",
        type=str.lower,
        default=None,
        choices=FORMAT_NAMES,
        help="output format, any case (default: from the suffix of -o)",
    )
    p.add_argument("-o", "--out", type=Path, required=True, help="file to write")
    p.add_argument(
        "--gaps",
        choices=GAP_POLICIES,
        default="fill",
        help="missing joints or frames: fill (temporal model, marked; default), refuse, "
        "split (one file per complete stretch), keep (csv/trc/c3d/json only)",
    )
    p.add_argument(
        "--naming",
        choices=NAMING_PRESETS,
        default="stc",
        help="bone names of BVH/glTF: stc (joint table), mixamo, humanik, cmu",
    )
    p.add_argument(
        "--rest-pose", choices=REST_POSES, default="t", help="BVH/glTF rest pose: t or a"
    )
    p.add_argument(
        "--rest-frame", action="store_true", help="BVH: one rest-pose frame before the take"
    )
    p.add_argument(
        "--opensim",
        action="store_true",
        help="TRC: also write <name>_model.osim (markers at the joint centres) and "
        "<name>_ik_setup.xml for OpenSim inverse kinematics",
    )
    p.set_defaults(func=_cmd_export)


def _cmd_export(args: argparse.Namespace) -> int:
    from stc_service.cli_errors import OutputPathError, check_output_file
    from stc_service.export.checks import ExportError
    from stc_service.export.formats import export_files, format_for_path
    from stc_service.export.opensim import opensim_files
    from stc_service.export.options import ExportOptions
    from stc_service.export.skeleton_json import read_skeleton_with_provenance
    from stc_service.fileio import atomic_write_bytes
    from stc_service.skeleton.sequence import SkeletonFormatError

    try:
        fmt = format_for_path(args.out, args.format)
        check_output_file(args.out)
        sequence, provenance = read_skeleton_with_provenance(args.skeleton)
        options = ExportOptions(
            gaps=args.gaps,
            naming=args.naming,
            rest_pose=args.rest_pose,
            rest_frame=args.rest_frame,
            filename=args.out.name,
        )
        result = export_files(sequence, fmt.name, options, provenance)
        if args.opensim and fmt.name != "trc":
            raise ExportError("--opensim goes with a TRC export (-o take.trc)")
        extra = {}
        for part in result.parts if args.opensim else ():
            extra.update(opensim_files(part.take.sequence, part.filename))
    except (ExportError, OutputPathError, SkeletonFormatError) as exc:
        raise UserError(str(exc)) from None
    for name, data in extra.items():
        atomic_write_bytes(args.out.with_name(name), data)
        out(f"wrote {args.out.with_name(name)}")
    for part in result.parts:
        path = args.out.with_name(part.filename)
        atomic_write_bytes(path, part.data)
        out(
            f"wrote {path} ({fmt.name}, frames {part.first_frame}..{part.last_frame}, "
            f"{len(part.data)} bytes)"
        )
    for line in result.report.lines():
        out(line)
    return 0
