"""``stc calibrate``: boards, simulated calibration takes, calibrating a take."""

from __future__ import annotations

import argparse
from pathlib import Path

from stc_service.cli.common import UserError, default_rig_path, given, out


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "calibrate",
        help="ChArUco / SfM rig calibration, boards and simulated calibration takes",
        description="stc calibrate board -o board.pdf|png: print a ChArUco board.  "
        "stc calibrate take --rig RIG -o DIR: film a calibration take on the simulated rig.  "
        "stc calibrate CAPTURE_DIR -o rig.yaml [--method charuco|sfm]: calibrate a take.",
    )
    p.add_argument("target", help="'board', 'take', or a recorded calibration take directory")
    p.add_argument(
        "-o", "--out", type=Path, required=True, help="board PDF/PNG, take folder or rig YAML"
    )
    p.add_argument("--squares", default=None, help="board squares COLSxROWS (default 7x5)")
    p.add_argument("--square-mm", type=float, default=None, help="square side (default 80)")
    p.add_argument("--marker-mm", type=float, default=None, help="marker side (default 60)")
    p.add_argument("--dict", dest="dictionary", default=None, help="e.g. DICT_5X5_100")
    p.add_argument(
        "--method", choices=("charuco", "sfm"), default="charuco", help="calibration method"
    )
    p.add_argument("--allow-missing", action="store_true", help="leave out unseen cameras")
    p.add_argument("--report", type=Path, default=None, help="write the per-camera report")
    p.add_argument("--rig", type=Path, default=None, help="take: the simulated rig")
    p.add_argument("--scale", type=float, default=0.25, help="take: render scale")
    p.add_argument("--scene", choices=("board", "sfm"), default="board", help="take: scene")
    p.add_argument("--seed", type=int, default=0, help="take: seed")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output")
    p.set_defaults(func=_cmd_calibrate)


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from stc_service.calibration import commands
    from stc_service.calibration.board import BoardSpec
    from stc_service.calibration.errors import CalibrationError

    try:
        board = None
        chosen = given(
            squares=args.squares,
            square_mm=args.square_mm,
            marker_mm=args.marker_mm,
            dictionary=args.dictionary,
        )
        if chosen or args.target == "board":
            board = BoardSpec.from_cli(**chosen)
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
        out(line)
    return 0
