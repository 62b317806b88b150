"""``stc reconstruct``, ``stc process``, ``stc skeleton``: the method on files, on the queue."""

from __future__ import annotations

import argparse
from pathlib import Path

from stc_service.cli.common import UserError, out, read_skeleton_arg


def _add_workers(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=int, default=2, help="embedded Dask workers (default 2)")
    p.add_argument(
        "--scheduler", default=None, help="Dask scheduler tcp://host:port (default: embedded)"
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _add_strict_views(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--strict-views",
        action="store_true",
        help="an unusable camera image fails its frame (default: the view is dropped and "
        "recorded, like a missing one)",
    )


def _add_capture_command(
    sub: argparse._SubParsersAction, name: str, help_text: str, out_help: str
) -> argparse.ArgumentParser:
    """A command on a recorded capture: its directory, ``-o``, the views and queue options."""
    p = sub.add_parser(name, help=help_text)
    p.add_argument("capture_dir", type=Path, help="recorded capture directory")
    p.add_argument("-o", "--out", type=Path, required=True, help=out_help)
    _add_strict_views(p)
    _add_workers(p)
    p.set_defaults(func=_cmd_pipeline, target=name)
    return p


def register(sub: argparse._SubParsersAction) -> None:
    p = _add_capture_command(
        sub,
        "reconstruct",
        "capture directory -> one body mesh (PLY) per frame",
        "mesh directory to write",
    )
    p.add_argument("--debug", type=Path, default=None, help="also write a contact sheet here")
    p.add_argument("--debug-frame", type=int, default=None, help="its frame (default: middle)")

    p = _add_capture_command(
        sub,
        "process",
        "capture directory -> skeleton JSON (the whole method)",
        "skeleton JSON (final stage)",
    )
    p.add_argument("--plot", type=Path, default=None, help="also draw the skeleton to this PNG")

    p = sub.add_parser("skeleton", help="mesh sequence -> skeleton JSON")
    p.add_argument("mesh_dir", type=Path, help="directory of .ply/.obj meshes, one per frame")
    p.add_argument("--fps", type=float, required=True, help="frame rate of the mesh sequence")
    p.add_argument("--up", choices=("z", "y"), default="z", help="up axis of the meshes")
    p.add_argument(
        "--units", choices=("m", "dm", "cm", "mm"), default="m", help="units of the meshes"
    )
    p.add_argument("-o", "--out", type=Path, required=True, help="skeleton JSON (final stage)")
    _add_workers(p)
    p.set_defaults(func=_cmd_pipeline, target="skeleton")


def _cmd_pipeline(args: argparse.Namespace) -> int:
    from stc_service.jobs import commands
    from stc_service.jobs.cluster import ClusterUnavailableError
    from stc_service.jobs.errors import JobInputError
    from stc_service.jobs.params import PipelineParams

    if args.workers < 1:
        raise UserError("--workers must be >= 1")
    run = commands.QueueRun(args.workers, args.scheduler, progress=not args.no_progress)
    views = PipelineParams().with_strict_views(getattr(args, "strict_views", False))
    if getattr(args, "debug", None) is not None:
        from stc_service.diagnostics import DiagnosticsError, write_debug_sheet

        try:
            sheet = write_debug_sheet(args.capture_dir, args.debug, args.debug_frame)
        except DiagnosticsError as exc:
            raise UserError(str(exc)) from None
        out(f"contact sheet of frame {sheet.frame} -> {sheet.path}: {sheet.verdict}")
    try:
        if args.target == "reconstruct":
            summary = commands.reconstruct_command(args.capture_dir, args.out, run, params=views)
        elif args.target == "process":
            summary = commands.process_command(args.capture_dir, args.out, run, params=views)
        else:
            summary = commands.skeleton_command(
                args.mesh_dir, args.fps, args.up, args.units, args.out, run
            )
    except (JobInputError, ClusterUnavailableError) as exc:
        raise UserError(str(exc)) from None
    for line in commands.format_summary(summary, args.out):
        out(line)
    if summary.ok and getattr(args, "plot", None):
        from stc_service.export.plot import plot_sequence

        plot_sequence(read_skeleton_arg(args.out), args.plot)
        out(f"  plot -> {args.plot}")
    return 0 if summary.ok else 1
