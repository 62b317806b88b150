"""``stc plot``, ``stc eval``, ``stc export``: reading, scoring and converting skeleton files."""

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
    p.add_argument("--reference", type=Path, default=None, help="e.g. ground_truth.json, in grey")
    p.set_defaults(func=_cmd_plot)


def _cmd_plot(args: argparse.Namespace) -> int:
    from stc_service.export.plot import pick_frames, plot_sequence

    sequence = read_skeleton_arg(args.skeleton)
    reference = read_skeleton_arg(args.reference) if args.reference else None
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
    p.set_defaults(func=_cmd_eval)


def _cmd_eval(args: argparse.Namespace) -> int:
    import json

    from stc_service.skeleton.metrics import evaluate, format_table

    pred, gt = read_skeleton_arg(args.pred), read_skeleton_arg(args.gt)
    common = np.intersect1d(pred.frame_indices, gt.frame_indices)
    if common.size == 0:
        raise UserError("the two skeletons share no frame index")
    pick_pred = np.searchsorted(pred.frame_indices, common)
    pick_gt = np.searchsorted(gt.frame_indices, common)
    report = evaluate(pred.joints[pick_pred], gt.joints[pick_gt], fps=pred.fps)
    doc = {"pred": str(args.pred), "gt": str(args.gt), "stage": pred.stage, **report.to_dict()}
    out(format_table(report))
    out(json.dumps(doc))
    if args.json_out:
        from stc_service.fileio import atomic_write_json

        atomic_write_json(args.json_out, doc)
    return 0


# --- stc export --------------------------------------------------------------------
def register_export(sub: argparse._SubParsersAction) -> None:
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

    sequence = read_skeleton_arg(args.skeleton)
    try:
        data = export_sequence(sequence, args.format)
    except ExportError as exc:
        raise UserError(str(exc)) from None
    atomic_write_bytes(args.out, data)
    out(f"wrote {args.out} ({args.format}, {sequence.n_frames} frames, {len(data)} bytes)")
    return 0
